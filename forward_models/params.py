"""Hyperparameters scikit-learn style: stored by ``__init__``, checked by one table.

:class:`Hyperparameters` gives a class ``get_params`` / ``set_params`` from the
keyword-only arguments of its ``__init__`` (which only stores them unchanged) and checks
them against its ``_parameter_constraints`` table (:mod:`forward_models.constraints`)
when the object is built and in ``set_params``; a predictor checks them again in ``fit``
(attributes may have been assigned directly).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

from forward_models.constraints import Constraint, validate_params

__all__ = ["Hyperparameters"]

_Self = TypeVar("_Self", bound="Hyperparameters")


class Hyperparameters:
    """Keyword-only ``__init__`` arguments as checked, round-tripping hyperparameters.

    Class attributes:
        _parameter_constraints: ``{hyperparameter: constraint}``; a name without one is
            not checked.
    """

    _parameter_constraints: ClassVar[Mapping[str, Constraint]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Check the hyperparameters once the outermost ``__init__`` has stored them."""
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)  # the signature (get_params, make) stays the class's own
        def checked_init(self: Hyperparameters, *args: Any, **kw: Any) -> None:
            init(self, *args, **kw)
            if type(self).__init__ is checked_init:  # not a subclass's super().__init__()
                self._validate_params()

        setattr(cls, "__init__", checked_init)  # noqa: B010 (mypy: no method assignment)

    # ----------------------------------------------------------------- parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values() if p.kind is p.KEYWORD_ONLY]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The hyperparameters, as passed to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self: _Self, **params: Any) -> _Self:
        """Change hyperparameters; returns ``self``.

        Raises:
            ValueError: an unknown name, or a value its constraint refuses (then nothing
                is changed).
        """
        valid = self._param_names()
        for name in params:
            if name not in valid:
                raise ValueError(f"{type(self).__name__} has no parameter {name!r}; valid: {valid}")
        validate_params(self._parameter_constraints, {**self.get_params(), **params})
        for name, value in params.items():
            setattr(self, name, value)
        return self

    def _validate_params(self) -> None:
        """Check every hyperparameter against :attr:`_parameter_constraints`."""
        validate_params(self._parameter_constraints, self.get_params())

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"
