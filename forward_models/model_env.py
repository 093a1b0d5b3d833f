"""A fitted forward model as a Gymnasium environment, to learn policies inside the model.

The counterpart of mbrl-lib's ``mbrl.models.ModelEnv`` (a model, a ``termination_fn`` and
a ``reward_fn``) for the push worlds: the spaces are those of :class:`push_envs.PushEnv`,
so a policy trained in a :class:`ModelEnv` (e.g. by stable-baselines3) runs unchanged in
the simulated push env.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from forward_models.contract import ForwardModel, NotFittedError
from forward_models.rollout import KeptStillWarning, RolloutStepper, kept_still_message
from push_envs.data import PushDataset
from push_envs.env import PushEnv
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object
from push_envs.poses import normalise_quaternions
from push_envs.validation import check_finger_action, check_scalar

__all__ = ["ModelEnv"]

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray], float]
TerminationFn = Callable[[np.ndarray], bool]


class ModelEnv(gym.Env[np.ndarray, np.ndarray]):
    """A finger pushes an object whose motion a fitted forward model predicts.

    ## Description
    The learned counterpart of :class:`push_envs.PushEnv`: the finger moves exactly by the
    actions, and the object's next pose is the forward model's one-step prediction from
    its current pose. The env steps the model with its rollout stepper
    (``model.stepper``, :class:`forward_models.rollout.RolloutStepper`), the one that
    ``predict_rollout`` uses: the object waits for the finger's first contact (paper
    Section 8.3) and is predicted at every step after it, models with ``separate_finger``
    move it out of the finger, and one generator serves the whole episode. An episode
    therefore equals ``model.predict_rollout`` of its finger trajectory from its start
    pose (point estimates: with the model's own seed, ``random_state=None``; with
    ``sample``: ``n_samples=1`` and a seed the env draws from ``np_random`` at reset). A model without a stepper (the tuned physics
    engine, or any other :class:`~forward_models.ForwardModel`) is stepped by
    ``predict_rollout`` on the two-row finger trajectory ``[finger_t, finger_t+1]``.
    Nothing is simulated by the env itself: no PyBullet scene is created.

    ## Action Space
    ``Box(-0.01, 0.01, (3,), float64)``, as :class:`push_envs.PushEnv`.

    | index | action | unit |
    |---|---|---|
    | 0-2 | finger tip displacement along x, y, z of frame O | m per step (1/15 s) |

    The finger translates by the action exactly (its orientation is kept). NaN, infinite,
    out-of-bounds or wrongly shaped actions raise ``ValueError``.

    ## Observation Space
    ``Box((14,), float64)``, as :class:`push_envs.PushEnv`: poses
    ``[x, y, z, qx, qy, qz, qw]`` in frame O (the table surface, z up), metres,
    scalar-last unit quaternions.

    | index | observation | unit |
    |---|---|---|
    | 0-2 | finger tip centre position | m |
    | 3-6 | finger orientation quaternion | - |
    | 7-9 | predicted object position (object frame origin: the centre of its volume) | m |
    | 10-13 | predicted object orientation quaternion | - |

    ## Rewards
    ``reward_fn(obs, action, next_obs)`` with ``obs``, ``next_obs`` ``(14,)`` and ``action``
    ``(3,)``, returned as a Python ``float``; without one the reward is always 0.0.

    ## Starting State
    :meth:`reset` picks a recorded push of ``dataset`` with ``self.np_random`` (or the
    one of ``options={"episode": i}``) and starts from its first observed object pose and
    its first finger pose.

    ## Episode End
    Termination when ``termination_fn(next_obs)`` is true; without one, when the object
    leaves the 1.2 m square around the origin (``|x|`` or ``|y|`` above 0.6 m) or falls
    below the ground (``z < -0.1`` m), like :class:`push_envs.PushEnv`. A non-finite
    prediction always terminates: the observation then keeps the last finite object pose
    and ``info["prediction_finite"]`` is false. Truncation after ``max_episode_steps``
    steps, inside the env (it is not registered with ``gym.make``, so no ``TimeLimit``
    wrapper is added).

    ## Info
    The same keys at reset and at every step: ``step`` (steps taken), ``object_pose``
    (the object pose of the observation, ``(7,)``), ``episode_index`` (the recorded push the
    episode started from) and ``prediction_finite``.

    ## Arguments
    | argument | default | description |
    |---|---|---|
    | ``model`` | required | a fitted forward model (:class:`~forward_models.ForwardModel`) |
    | ``dataset`` | required | a :class:`~push_envs.data.PushDataset`: the start states |
    | ``reward_fn`` | ``None`` | ``(obs, action, next_obs) -> float``; ``None``: 0.0 |
    | ``termination_fn`` | ``None`` | ``next_obs -> bool``; ``None``: leaves the workspace |
    | ``max_episode_steps`` | ``150`` | truncation (10 s at 15 Hz) |
    | ``obj`` | ``None`` | the object to predict for (``ObjectSpec`` or name); ``None``: the dataset's one object |
    | ``sample`` | ``False`` | density models: draw each step (``n_samples=1``) instead of the point estimate |

    Raises:
        NotFittedError: ``model`` is not fitted.
        ValueError: any other bad argument (wrong types, an empty dataset, a dataset of
            several objects without ``obj``, ``sample=True`` with a non-density model).
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    # the push envs' own: the step bound, the workspace, the "fell off the table" height
    MAX_STEP, WORKSPACE, FLOOR = PushEnv.MAX_STEP, PushEnv.WORKSPACE, PushEnv.FLOOR

    def __init__(
        self,
        model: ForwardModel,
        dataset: PushDataset,
        *,
        reward_fn: RewardFn | None = None,
        termination_fn: TerminationFn | None = None,
        max_episode_steps: int = 150,
        obj: ObjectSpec | str | None = None,
        sample: bool = False,
    ) -> None:
        if not getattr(model, "is_fitted", True):
            name = getattr(model, "name", type(model).__name__)
            raise NotFittedError(f"this {name} is not fitted yet: call fit(dataset) first")
        if not isinstance(model, ForwardModel):
            raise ValueError(
                f"model must be a fitted ForwardModel (fit, predict_rollout), got {type(model).__name__}"
            )
        if not isinstance(dataset, PushDataset):
            raise ValueError(
                f"dataset must be a push_envs.data.PushDataset, got {type(dataset).__name__}"
            )
        if len(dataset) == 0:
            raise ValueError("dataset is empty: it must hold at least one push to start from")
        for label, fn in (("reward_fn", reward_fn), ("termination_fn", termination_fn)):
            if fn is not None and not callable(fn):
                raise ValueError(f"{label} must be callable or None, got {type(fn).__name__}")
        if not isinstance(sample, bool | np.bool_):
            raise ValueError(f"sample must be a bool, got {type(sample).__name__}")
        if sample and not getattr(model, "is_density", False):
            name = getattr(model, "name", type(model).__name__)
            raise ValueError(f"sample=True needs a density model (KDE, KDEF); {name} is not one")
        self.model = model
        self.dataset = dataset
        self.obj = self._resolve_object(obj, dataset)
        self.reward_fn = reward_fn
        self.termination_fn = termination_fn
        self.max_episode_steps = int(
            check_scalar(max_episode_steps, "max_episode_steps", int, min_val=1)
        )
        self.sample = bool(sample)
        self.render_mode = None

        self.action_space = spaces.Box(-self.MAX_STEP, self.MAX_STEP, shape=(3,), dtype=np.float64)
        pose_low = np.array([-10.0, -10.0, -10.0, -1.0, -1.0, -1.0, -1.0])
        self.observation_space = spaces.Box(
            np.tile(pose_low, 2), -np.tile(pose_low, 2), shape=(14,), dtype=np.float64
        )
        self._finger: np.ndarray | None = None
        self._object = np.zeros(7)
        self._state = np.zeros(7)  # the pose fed back (its quaternion not renormalised)
        self._stepper: RolloutStepper | None = None
        self._t = 0
        self._episode = -1
        self._finite = True

    @staticmethod
    def _resolve_object(obj: ObjectSpec | str | None, dataset: PushDataset) -> ObjectSpec:
        if obj is None:
            objs = dataset.objects
            if len(objs) != 1:
                raise ValueError(
                    f"dataset holds pushes of {[o.name for o in objs]}: pass obj= (one "
                    "object) to choose which the model predicts for"
                )
            return objs[0]
        if isinstance(obj, str):
            known = [o for o in dataset.objects if o.name == obj]
            return known[0] if known else get_object(obj)
        if not isinstance(obj, ObjectSpec):
            raise ValueError(
                f"obj must be one ObjectSpec or an object name, got {type(obj).__name__}"
            )
        return obj

    # ----------------------------------------------------------------- helpers
    def _observation(self) -> np.ndarray:
        assert self._finger is not None
        return np.concatenate([self._finger, self._object])

    def _info(self) -> dict[str, Any]:
        return {
            "step": self._t,
            "object_pose": self._object.copy(),
            "episode_index": self._episode,
            "prediction_finite": self._finite,
        }

    def _default_termination(self, obs: np.ndarray) -> bool:
        pose = obs[7:]
        return bool(abs(pose[:2]).max() > self.WORKSPACE or pose[2] < self.FLOOR)

    def _new_stepper(self) -> RolloutStepper | None:
        """The model's stepper for one episode (``None``: the model has none)."""
        make_stepper = getattr(self.model, "stepper", None)
        if not callable(make_stepper):
            return None
        # as predict_rollout: point estimates with the model's own seed (random_state=None),
        # draws (sample) with a seed of the env's
        seed = int(self.np_random.integers(2**63 - 1)) if self.sample else None
        stepper = make_stepper(self.obj, n=1, sample=self.sample, random_state=seed)
        return stepper if isinstance(stepper, RolloutStepper) else None

    def _predict(self, finger: np.ndarray, finger_next: np.ndarray) -> np.ndarray:
        """The next fed-back object pose ``(7,)`` after the finger moves ``finger -> finger_next``."""
        if self._stepper is not None:
            stepper = self._stepper
            before = int(stepper.unsupported_steps[0])
            nxt = stepper.advance(self._state[None], finger[None], finger_next[None])[0]
            if stepper.unsupported_steps[0] > before:
                warnings.warn(
                    kept_still_message(stepper.label, stepper.reason, "ModelEnv step", 1),
                    KeptStillWarning,
                    stacklevel=3,  # _predict < step < caller
                )
            return nxt
        # a model without a stepper: a two-row rollout, seeded from np_random at every
        # step (used or not), so the env's random stream is independent of the model
        seed = int(self.np_random.integers(2**63 - 1))
        own_seed = getattr(self.model, "random_state", None)
        random_state = seed if self.sample or own_seed is None else None
        out = self.model.predict_rollout(
            self._state,
            np.stack([finger, finger_next]),
            obj=self.obj,
            n_samples=1 if self.sample else None,
            random_state=random_state,
        )
        return np.asarray(out, dtype=np.float64).reshape(-1, 7)[-1]

    # ----------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start from a recorded push; returns the observation ``(14,)`` and the info dict.

        ``options={"episode": i}`` starts from push ``i`` of the dataset; by default one
        is drawn from ``self.np_random``.
        """
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"episode"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: ['episode']")
        n = len(self.dataset)
        if "episode" in options:
            index = options["episode"]
            if (
                isinstance(index, bool | np.bool_)
                or not isinstance(index, int | np.integer)
                or not 0 <= index < n
            ):
                raise ValueError(
                    f"options['episode'] must be an int in [0, {n}) (a push of the dataset), "
                    f"got {index!r}"
                )
            index = int(index)
        else:
            index = int(self.np_random.integers(n))
        episode = self.dataset[index]
        self._episode = index
        self._finger = np.array(episode.finger_poses[0], dtype=np.float64)
        self._object = np.array(episode.object_poses[0], dtype=np.float64)
        self._state = self._object.copy()
        self._stepper = self._new_stepper()
        self._t = 0
        self._finite = True
        return self._observation(), self._info()

    def step(self, action: npt.ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the finger by ``action`` ``(3,)`` (m) and predict the object's next pose.

        Returns ``(observation (14,), reward, terminated, truncated, info)``.

        Warns:
            KeptStillWarning: the model could not predict this step and kept the object still.
        """
        if self._finger is None:
            raise RuntimeError("call reset() before step()")
        a = check_finger_action(action, self.MAX_STEP)
        obs = self._observation()
        finger_next = self._finger.copy()
        finger_next[:3] += a
        predicted = self._predict(self._finger, finger_next)
        self._finite = bool(np.isfinite(predicted).all())
        self._finger = finger_next
        if self._finite:
            self._state = predicted
            self._object = normalise_quaternions(predicted)
        self._t += 1
        next_obs = self._observation()
        if self.termination_fn is None:
            terminated = self._default_termination(next_obs)
        else:
            terminated = bool(self.termination_fn(next_obs.copy()))
        terminated = terminated or not self._finite
        truncated = self._t >= self.max_episode_steps
        reward = (
            0.0 if self.reward_fn is None else float(self.reward_fn(obs, a.copy(), next_obs.copy()))
        )
        return next_obs, reward, terminated, truncated, self._info()
