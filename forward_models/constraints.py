"""Declarative hyperparameter constraints, checked in one place (scikit-learn style).

A predictor class declares ``_parameter_constraints = {name: constraint}``;
:meth:`forward_models.BaseForwardModel._validate_params` checks every hyperparameter
against its constraint when the model is built, in ``set_params`` and again in ``fit``
(attributes may have been assigned directly). Each constraint's error names the
parameter, the value and what is allowed.

- :class:`Interval`: an ``int`` or ``float`` within bounds (optionally ``None``);
- :class:`Options`: one of a few values;
- :class:`Selectable`: a positive number or ``"select"`` (chosen on held-out pushes);
- :class:`NumberGrid`: a non-empty 1-D sequence of numbers within bounds;
- :class:`Satisfies`: any other check, a function that raises ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from push_envs.validation import check_choice, check_scalar

__all__ = [
    "Constraint",
    "Interval",
    "NumberGrid",
    "Options",
    "Satisfies",
    "Selectable",
    "positive_numbers",
    "validate_params",
]


class Constraint(Protocol):
    """What a hyperparameter may be: ``check`` raises ``ValueError`` otherwise."""

    def check(self, value: Any, name: str) -> None:
        """Raise ``ValueError`` naming ``name``, ``value`` and what is allowed."""
        ...


@dataclass(frozen=True)
class Interval:
    """A finite ``int`` or ``float`` (never ``bool``) between ``low`` and ``high``.

    ``closed`` says which bounds are allowed values (as
    :func:`push_envs.validation.check_scalar`'s ``include_boundaries``).
    """

    kind: type[int] | type[float]
    low: float | None = None
    high: float | None = None
    closed: Literal["both", "left", "right", "neither"] = "both"
    allow_none: bool = False

    def check(self, value: Any, name: str) -> None:
        """Raise ``ValueError`` unless ``value`` lies in the interval (or is an allowed ``None``)."""
        if value is None and self.allow_none:
            return
        try:
            check_scalar(
                value,
                name,
                self.kind,
                min_val=self.low,
                max_val=self.high,
                include_boundaries=self.closed,
            )
        except ValueError as exc:
            if not self.allow_none:
                raise
            raise ValueError(f"{exc} (or None)") from None


@dataclass(frozen=True)
class Options:
    """One of ``values`` (compared with ``==``; ``True``/``False`` for a flag)."""

    values: tuple[Any, ...]

    def check(self, value: Any, name: str) -> None:
        """Raise ``ValueError`` unless ``value`` is one of the options."""
        check_choice(value, name, self.values)


@dataclass(frozen=True)
class Selectable:
    """A positive number, or ``"select"``: the predictor chooses it on held-out pushes."""

    def check(self, value: Any, name: str) -> None:
        """Raise ``ValueError`` unless ``value`` is ``"select"`` or a positive number."""
        if isinstance(value, str) and value == "select":
            return
        try:
            check_scalar(value, name, float, min_val=0.0, include_boundaries="neither")
        except ValueError as exc:
            raise ValueError(f"{exc} (or 'select')") from None


@dataclass(frozen=True)
class NumberGrid:
    """A non-empty 1-D sequence of finite numbers in ``[low, high]`` (or ``None``).

    Attributes:
        low, high: the bounds of every value.
        low_open: ``low`` itself is not allowed.
        why: the physical reason for the bounds, added to the error.
        allow_none: ``None`` (a default grid) is allowed.
    """

    low: float
    high: float
    low_open: bool = False
    why: str = ""
    allow_none: bool = True

    def values(self, raw: Any, name: str) -> NDArray[np.float64]:
        """``raw`` as a checked ``(n,)`` float array (``raw`` must not be ``None``)."""
        if isinstance(raw, (str, bytes)):
            raise ValueError(f"{name} must be a sequence of numbers, got {raw!r}")
        try:
            grid = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a sequence of numbers, got {raw!r}") from exc
        if grid.ndim != 1 or len(grid) == 0:
            raise ValueError(f"{name} must be a non-empty 1-D sequence of numbers, got {raw!r}")
        too_low = (grid <= self.low) if self.low_open else (grid < self.low)
        bad = ~np.isfinite(grid) | (grid > self.high) | too_low
        if bad.any():
            interval = f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"
            why = f" ({self.why})" if self.why else ""
            raise ValueError(
                f"{name} holds non-physical values {grid[bad].tolist()}: each must lie in "
                f"{interval}{why}"
            )
        return grid

    def check(self, value: Any, name: str) -> None:
        """Raise ``ValueError`` unless ``value`` is such a grid (or an allowed ``None``)."""
        if value is None and self.allow_none:
            return
        self.values(value, name)


@dataclass(frozen=True)
class Satisfies:
    """Any other check: ``test(value, name)`` raises ``ValueError`` for a bad value."""

    test: Callable[[Any, str], Any]

    def check(self, value: Any, name: str) -> None:
        """Raise what ``test`` raises."""
        self.test(value, name)


def positive_numbers(value: Any, name: str) -> tuple[float, ...] | None:
    """``value`` as a tuple of positive finite floats (``None`` passes as ``None``).

    Raises:
        ValueError: ``value`` is empty, not a sequence, or holds a non-positive or
            non-finite number.
    """
    if value is None:
        return None
    problem = f"{name} must be a non-empty sequence of positive numbers, got {value!r}"
    if isinstance(value, str):
        raise ValueError(problem)
    try:
        grid = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(problem) from None
    if not grid or not all(np.isfinite(v) and v > 0 for v in grid):
        raise ValueError(problem)
    return grid


def validate_params(constraints: Mapping[str, Constraint], params: Mapping[str, Any]) -> None:
    """Check each of ``params`` that has a constraint, in the order of ``params``.

    Raises:
        ValueError: for the first parameter that breaks its constraint (the message
            names it, its value and what is allowed).
    """
    for name, value in params.items():
        constraint = constraints.get(name)
        if constraint is not None:
            constraint.check(value, name)
