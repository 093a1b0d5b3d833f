"""The registered kernel density predictors: ``KDEF`` (factorised), ``KDE`` (joint).

Both are :class:`~forward_models.kde.model._KernelModel` s (the one-step density and its
arg-max or draws); they differ in how a step's factors are built from the step
information: ``KDEF`` one global, one agent and one pooled environment expert per point
(eqs. 7-9), ``KDE`` one joint kernel set over the concatenated information (eqs. 13-15).
Each is registered under the paper's names, Table 3 x e/q/v (``KDEF-GAEq``, ``KDE-Ge``,
...). :func:`select_bandwidth_scale` chooses ``bandwidth_scale`` on held-out pushes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.contacts import INFO_SETS, StepInformation
from forward_models.features import Transitions
from forward_models.kde.density import KernelSet
from forward_models.kde.model import _KernelModel
from forward_models.kde.step import Factor, env_output_mask
from forward_models.parameterisation import PARAMETERISATIONS
from forward_models.registry import make, register
from forward_models.selection import Selection, select_hyperparameter
from push_envs.data import PushDataset

__all__ = ["KDE", "KDEF", "select_bandwidth_scale"]

_IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def _variant_names(algorithm: str) -> dict[str, dict[str, str]]:
    """Table 3 x e/q/v: ``{"KDEF-GAq": {"info": "GA", "rotation": "quat"}, ...}``."""
    return {
        f"{algorithm}-{info}{rot.letter}": {"info": info, "rotation": rot.name}
        for info in INFO_SETS
        for rot in PARAMETERISATIONS.values()
    }


def _identity_frames(n: int) -> NDArray[np.float64]:
    return np.broadcast_to(_IDENTITY, (n, 1, 7))


@register(_variant_names("KDEF"))
class KDEF(_KernelModel):
    """The factorised kernel density predictor (KDEF, eqs. 7-9), see the module docstring.

    Args:
        info: ``"G"``, ``"GA"`` or ``"GAE"`` (which experts exist).
        rotation: ``"euler"``, ``"quat"`` or ``"vmf"`` (the paper's e/q/v).
        bandwidth_scale: ``θ``, multiplies Silverman's bandwidths (standard deviations);
            or ``"select"``: the best of :data:`BANDWIDTH_CANDIDATES` on a seeded random
            ``select_fraction`` of the training pushes held out (the paper's selection
            over three values), then fitted on all of them; ``bandwidth_scale_`` is the
            value used (the default).
        select_fraction: share of the training pushes held out when
            ``bandwidth_scale="select"``.
        n_kernels: ``r``, kernels per factor and query.
        population: ``β``, differential evolution population per query.
        generations: most generations of differential evolution (it stops earlier when
            the population's log-density spread is below 0.05).
        crossover: ``α``, crossover probability.
        n_env_points: ``N`` environment points on the object (GAE).
        agent_distance: the agent expert applies closer than this (metres).
        env_distance: an environment expert applies closer than this to the ground (m).
        global_frame: frame of the global input x_G: ``"heading"`` (the object's heading
            frame, invariant to where it stands and which way it faces), ``"world"``
            (eq. 3 literally) or ``"auto"`` (heading on flat ground, world on uneven);
            see :mod:`forward_models.contacts`.
        separate_finger: after each predicted rollout step, move the object out of the
            finger tip sphere along the contact normal where they overlap
            (:func:`forward_models.consistency.separate_finger`, beyond the paper); also
            at a step kept still for want of kernels, where the finger then pushes the
            object out of its way.
        smoothing: Savitzky-Golay window (frames) applied to the tracked training poses,
            ``"auto"`` (smooth only data with tracking noise) or ``None``; see
            :mod:`forward_models.smoothing`. The fitted ``smoothing_window_`` says which.
        contact_weighting: ``"complement"``: the contact experts' support weights are
            multiplied by ``1 - tau_G``, so they decide where the global expert has no
            data and stay out where it has; ``"product"``: every expert with its own
            support weight (the paper's product, tempered).
        support_radius: a factor's weight in the product falls from 1 to 0 as its nearest
            kernel goes from ``support_radius / 2`` to ``support_radius`` bandwidths (RMS
            per input dimension, bandwidths of ``bandwidth_scale = 1``) from the query
            (:func:`~forward_models.kde.density.support_weights`); ``None``: always 1,
            as in the paper.
        point_estimate: ``"mode"`` (the paper: DE's arg-max of the product) or
            ``"mean"`` (the product's mean from importance-weighted draws; where each
            is better: docs/design-notes.md, "KDEF point estimate: mode or mean").
        random_state: default seed of ``predict_rollout`` when it is given none.
    """

    _algorithm = "KDEF"

    @property
    def accepts_several_objects(self) -> bool:  # type: ignore[override]
        """Models with contact experts pool several objects."""
        return self.info in ("GA", "GAE")

    def _build(self, tr: Transitions) -> None:
        param, theta = self.param_, self.bandwidth_scale_
        self.global_ = KernelSet.fit(param, tr.info.global_x, tr.global_y[:, None], theta)
        self.agent_ = None
        self.env_ = None
        if "A" in self.info and tr.info.agent_on.any():
            on = tr.info.agent_on
            self.agent_ = KernelSet.fit(param, tr.info.agent_x[on], tr.agent_y[on][:, None], theta)
        if "E" in self.info and tr.info.env_on.any():
            on = tr.info.env_on
            self.env_ = KernelSet.fit(
                param, tr.info.env_x[on][:, None], tr.env_y[on][:, None], theta
            )
            self.env_.y_mask = env_output_mask(param)

    def _kernel_sets(self) -> dict[str, KernelSet]:
        sets = {"global": self.global_}
        if self.agent_ is not None:
            sets["agent"] = self.agent_
        if self.env_ is not None:
            sets["env"] = self.env_
        return sets

    def _restore(self, sets: dict[str, KernelSet]) -> None:
        self.global_ = sets["global"]
        self.agent_ = sets.get("agent")
        self.env_ = sets.get("env")
        if self.env_ is not None:
            self.env_.y_mask = env_output_mask(self.param_)

    def _factors(self, si: StepInformation, n: int) -> list[Factor]:
        factors = [Factor(self.global_, si.global_x, _identity_frames(n), np.ones(n, bool))]
        if self.agent_ is not None:
            factors.append(Factor(self.agent_, si.agent_x, si.agent_frame[:, None], si.agent_on))
        if self.env_ is not None:
            n_pts = si.env_frames.shape[0]
            for k in range(n_pts):
                frames = np.broadcast_to(si.env_frames[k], (n, 1, 7))
                factors.append(Factor(self.env_, si.env_x[:, k : k + 1], frames, si.env_on[:, k]))
        return factors


@register(_variant_names("KDE"))
class KDE(_KernelModel):
    """The unfactorised kernel density predictor (KDE, eqs. 13-15): one joint density.

    Same arguments as :class:`KDEF`; with ``info="GA"``/``"GAE"`` the contact inputs and
    outputs are concatenated to the global ones (a single context: no pooling), and every
    part of a kernel is always used (there are no experts to switch off).
    """

    _algorithm = "KDE"

    def _build(self, tr: Transitions) -> None:
        si = tr.info
        x = np.concatenate([si.global_x, si.agent_x, si.env_x], axis=1)
        y = np.concatenate([tr.global_y[:, None], tr.agent_y[:, None], tr.env_y], axis=1)
        if "A" not in self.info:
            y = y[:, :1]
        self.joint_ = KernelSet.fit(self.param_, x, y, self.bandwidth_scale_)

    def _kernel_sets(self) -> dict[str, KernelSet]:
        return {"joint": self.joint_}

    def _restore(self, sets: dict[str, KernelSet]) -> None:
        self.joint_ = sets["joint"]

    def _factors(self, si: StepInformation, n: int) -> list[Factor]:
        x = np.concatenate([si.global_x, si.agent_x, si.env_x], axis=1)
        frames = [_identity_frames(n)]
        if "A" in self.info:
            frames.append(si.agent_frame[:, None])
        if "E" in self.info:
            frames.append(np.broadcast_to(si.env_frames, (n, *si.env_frames.shape)))
        return [Factor(self.joint_, x, np.concatenate(frames, axis=1), np.ones(n, bool))]


# ---------------------------------------------------------------------- model selection
def select_bandwidth_scale(
    dataset: PushDataset,
    holdout: PushDataset,
    candidates: tuple[float, ...] = (0.25, 0.5, 1.0),
    *,
    model: str | BaseForwardModel = "KDEF-GAq",
    random_state: int = 0,
) -> Selection:
    """The paper's model selection (§9.2): bandwidth scales tried on hold-out pushes.

    :func:`forward_models.selection.select_hyperparameter` over ``bandwidth_scale``: each
    candidate ``θ`` is fitted on ``dataset`` and scored by the normalised error of its
    rollouts of the ``holdout`` pushes against their observed poses.

    Args:
        dataset: training pushes.
        holdout: hold-out pushes (never the test pushes).
        candidates: bandwidth scales to try (ties go to the first).
        model: a registered KDE/KDEF name or a predictor whose other hyperparameters
            are kept.
        random_state: seed of the hold-out rollouts.
    """
    proto = make(model) if isinstance(model, str) else model
    values = [float(theta) for theta in candidates]
    return select_hyperparameter(
        proto, "bandwidth_scale", values, dataset, holdout, random_state=random_state
    )
