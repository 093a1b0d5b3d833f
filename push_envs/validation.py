"""Parameter checks shared by the three packages, in the spirit of scikit-learn's ``check_scalar``.

Each check returns the value it accepted (as a plain Python number) or raises a
``ValueError`` that names the parameter, the rule and the value it got.
"""

from __future__ import annotations

import numbers
from typing import Any, Literal, TypeVar

import numpy as np

__all__ = ["check_choice", "check_finger_action", "check_scalar"]

Number = TypeVar("Number", int, float)

_BOUNDARIES = ("both", "left", "right", "neither")


def check_scalar(
    value: Any,
    name: str,
    target_type: type[Number],
    *,
    min_val: float | None = None,
    max_val: float | None = None,
    include_boundaries: Literal["both", "left", "right", "neither"] = "both",
    allow_none: bool = False,
) -> Any:
    """``value`` checked to be a finite scalar of ``target_type`` within bounds.

    Args:
        value: the parameter's value.
        name: its name, for the error message.
        target_type: ``int`` (any integral number, not ``bool``) or ``float`` (any real
            number, not ``bool``; returned as a Python ``float``).
        min_val: lower bound, or ``None`` for none.
        max_val: upper bound, or ``None`` for none.
        include_boundaries: which bounds are allowed values: ``"both"``, ``"left"``
            (``min_val`` only), ``"right"`` (``max_val`` only) or ``"neither"``.
        allow_none: ``None`` is accepted (and returned) as "not set".

    Returns:
        ``value`` as ``int`` or ``float`` (or ``None`` where allowed).

    Raises:
        ValueError: naming ``name``, when the value has the wrong type, is not finite or
            lies outside the bounds.
    """
    if include_boundaries not in _BOUNDARIES:
        raise ValueError(
            f"include_boundaries must be one of {_BOUNDARIES}, got {include_boundaries!r}"
        )
    if value is None and allow_none:
        return None
    abstract = numbers.Integral if target_type is int else numbers.Real
    kind = "an integer" if target_type is int else "a number"
    if allow_none:
        kind += " or None"
    if isinstance(value, bool) or not isinstance(value, abstract):
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    out = int(value) if target_type is int else float(value)  # type: ignore[call-overload]
    if out != out or out in (float("inf"), float("-inf")):
        raise ValueError(f"{name} must be finite, got {value!r}")
    low_closed = include_boundaries in ("both", "left")
    high_closed = include_boundaries in ("both", "right")
    too_low = min_val is not None and (out < min_val if low_closed else out <= min_val)
    too_high = max_val is not None and (out > max_val if high_closed else out >= max_val)
    if too_low or too_high:
        low = "-inf" if min_val is None else f"{min_val:g}"
        high = "inf" if max_val is None else f"{max_val:g}"
        interval = f"{'[' if low_closed and min_val is not None else '('}{low}, {high}"
        interval += "]" if high_closed and max_val is not None else ")"
        raise ValueError(f"{name} must be {kind} in {interval}, got {value!r}")
    return out


def check_choice(value: Any, name: str, choices: tuple[Any, ...] | list[Any]) -> Any:
    """``value`` checked to be one of ``choices`` (the error lists them)."""
    if isinstance(value, (list, dict, set)) or value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def check_finger_action(action: Any, max_step: float) -> np.ndarray:
    """``action`` as a float64 finger displacement ``(3,)`` (m per step) within ``max_step``.

    Raises:
        ValueError: a wrong shape, NaN or infinite values, or a value beyond ``max_step``.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"action must have shape (3,) (finger displacement in m), got {a.shape}")
    # one comparison rejects NaN, infinities and out-of-bound values alike
    if not abs(a).max() <= max_step + 1e-12:
        problem = (
            "NaN or infinite values"
            if not np.isfinite(a).all()
            else f"values beyond +/-{max_step} m"
        )
        raise ValueError(f"action {a} has {problem} (finger displacement per step, metres)")
    return a
