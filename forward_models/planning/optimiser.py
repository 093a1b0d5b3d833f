"""What a trajectory optimiser is: action sequences in, costs out, the best sequence back.

An optimiser minimises an :data:`Objective` over action sequences ``(H, D)`` within box
bounds, from a :class:`WarmStart`, drawing from the generator it is given; it returns an
:class:`OptimiserResult`. It knows nothing of models, observations or time: the
receding-horizon agent (:class:`~forward_models.planning.RecedingHorizonAgent`) builds the
objective and shifts the warm start between re-optimisations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.planning.sampling import shift_plans

__all__ = ["Objective", "OptimiserResult", "TrajectoryOptimiser", "WarmStart"]

Objective = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""Costs ``(N,)`` (lower is better) of ``N`` action sequences ``(N, H, D)``."""


class WarmStart(NamedTuple):
    """Where an optimisation starts from.

    Attributes:
        mean: ``(H, D)`` the mean of the sampling distribution.
        elites: ``(K, H, D)`` sequences evaluated again as candidates (iCEM's kept elites;
            ``K = 0`` for none).
    """

    mean: NDArray[np.float64]
    elites: NDArray[np.float64]

    @classmethod
    def zeros(cls, horizon: int, dims: int) -> WarmStart:
        """The cold start: a zero mean ``(horizon, dims)`` and no elites."""
        return cls(np.zeros((horizon, dims)), np.zeros((0, horizon, dims)))

    def shifted(self, steps: int) -> WarmStart:
        """Advanced by ``steps`` executed steps: each sequence drops its first ``steps``, ends in 0."""
        return WarmStart(shift_plans(self.mean, steps), shift_plans(self.elites, steps))


class OptimiserResult(NamedTuple):
    """What an optimisation found.

    Attributes:
        plan: ``(H, D)`` the sequence to execute.
        cost: the cost the optimiser reports for it (see each optimiser); ``inf`` when
            every candidate's cost was infinite or NaN.
        found_at: ``(call, row)``: the objective call (0-based) and the candidate row
            whose cost is ``cost``, so that a caller can look up what it computed beside
            the cost; ``None`` when no candidate was chosen.
        warm_start: where the next optimisation should start from, once shifted by the
            steps executed meanwhile (:meth:`WarmStart.shifted`).
    """

    plan: NDArray[np.float64]
    cost: float
    found_at: tuple[int, int] | None
    warm_start: WarmStart


class TrajectoryOptimiser(Protocol):
    """A sampling optimiser of action sequences (:class:`CEMOptimiser`, :class:`MPPIOptimiser`).

    Attributes:
        n_candidates: sequences per objective call.
        n_iterations: objective calls per optimisation.
    """

    n_candidates: int
    n_iterations: int

    def optimise(
        self, objective: Objective, warm_start: WarmStart, rng: np.random.Generator
    ) -> OptimiserResult:
        """Minimise ``objective`` from ``warm_start``, drawing from ``rng``."""
        ...


def check_bounds(
    bounds: tuple[ArrayLike, ArrayLike],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``bounds`` ``(low, high)`` as float64 arrays (scalars or ``(D,)``), ``low < high``."""
    try:
        low, high = (np.asarray(b, dtype=np.float64) for b in bounds)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"bounds must be a pair (low, high) of numbers or arrays: {exc}") from exc
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise ValueError(
            f"bounds must be finite with low < high, got low={low.tolist()}, high={high.tolist()}"
        )
    return low, high


def evaluate(objective: Objective, candidates: NDArray[np.float64]) -> NDArray[np.float64]:
    """``objective(candidates)`` checked to be ``(N,)``, with NaN and ``-inf`` made ``inf``."""
    costs = np.asarray(objective(candidates), dtype=np.float64)
    if costs.shape != (len(candidates),):
        raise ValueError(
            f"the objective returned costs of shape {costs.shape}, expected ({len(candidates)},)"
        )
    # a NaN cost (e.g. a diverged prediction) must never win
    return np.where(np.isfinite(costs), costs, np.inf)
