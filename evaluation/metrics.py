"""The paper's performance measure (eqs. 21-23) and physical plausibility.

The implementation lives in :mod:`forward_models.metrics`, below the predictors, because
model selection inside ``fit`` (bandwidth scales, ``init_D``, the physics grid search)
scores candidates with the same rollout error; this module is the evaluation layer's name
for it, as the design documents it. The library's own code and tests import
:mod:`forward_models.metrics`.
"""

from forward_models.metrics import (
    DEFAULT_INSIDE_TOLERANCE,
    DEFAULT_RANGE_MEASURE,
    RANGE_MEASURES,
    ErrorResult,
    first_contact_steps,
    normalised_error,
)

__all__ = [
    "DEFAULT_INSIDE_TOLERANCE",
    "DEFAULT_RANGE_MEASURE",
    "RANGE_MEASURES",
    "ErrorResult",
    "first_contact_steps",
    "normalised_error",
]
