"""Forward models of push-manipulated objects (Kopicki et al.).

Every predictor keeps the :class:`ForwardModel` contract (``fit`` and
``predict_rollout``, see :class:`ForwardModel`) and is built by its paper name::

    import forward_models
    model = forward_models.make("Stationary").fit(dataset)
    poses = model.predict_rollout(pose0, finger_poses)      # (T+1, 7)
    model.save("model.npz"); same = forward_models.load("model.npz")

Predicting never changes a model; steps it could not predict are counted
(``return_info=True``) and warned (:class:`KeptStillWarning`). What ``fit`` chose is
``model.selected_params_`` (and a tuned engine's ``model.tuned_params_``). A predictor of
one's own is checked against the contract by
:func:`forward_models.testing.check_forward_model`.
"""

from forward_models.base import BaseForwardModel, clone
from forward_models.baselines import Stationary
from forward_models.contract import (
    FittedForwardModel,
    ForwardModel,
    NotFittedError,
    RolloutInfo,
    resolve_object,
)
from forward_models.ensemble import ProbabilisticEnsemble
from forward_models.hybrid import HybridPyBullet
from forward_models.io import load_model as load
from forward_models.kde import KDE, KDEF
from forward_models.lwpr.model import LWPRModel
from forward_models.model_env import ModelEnv
from forward_models.modular import ModularPredictor
from forward_models.registry import aliases, available, make, register
from forward_models.rollout import KeptStillWarning, RolloutStepper, StepResult
from forward_models.tuned_pybullet import TunedPyBullet

__all__ = [
    "KDE",
    "KDEF",
    "BaseForwardModel",
    "FittedForwardModel",
    "ForwardModel",
    "HybridPyBullet",
    "KeptStillWarning",
    "LWPRModel",
    "ModelEnv",
    "ModularPredictor",
    "NotFittedError",
    "ProbabilisticEnsemble",
    "RolloutInfo",
    "RolloutStepper",
    "Stationary",
    "StepResult",
    "TunedPyBullet",
    "aliases",
    "available",
    "clone",
    "load",
    "make",
    "register",
    "resolve_object",
]
