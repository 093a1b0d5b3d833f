"""The evaluation tests' row factory: a :class:`ResultRow` from the few fields a test sets."""

from __future__ import annotations

from evaluation.results import ResultRow


def result_row(
    experiment: str,
    model: str,
    norm: float,
    se: float = 0.01,
    n_train: int = -1,
    pen: float = 0.0,
    *,
    n_pushes: int = 50,
) -> ResultRow:
    """A row of ``norm ± se``, E_av of ``100 x`` those in millimetres, penetration ``pen``."""
    return ResultRow(
        experiment=experiment,
        model=model,
        norm=norm,
        norm_se=se,
        avg_mm=100 * norm,
        avg_se_mm=100 * se,
        penetration_fraction=pen,
        table_penetration_fraction=0.0,
        finger_penetration_fraction=pen,
        finger_inside_fraction=0.0,
        kept_still_fraction=0.0,
        n_pushes=n_pushes,
        seconds=1.0,
        n_train=n_train,
    )
