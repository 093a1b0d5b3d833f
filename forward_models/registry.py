"""Building predictors by the paper's names: ``forward_models.make("KDEF-GAEq")``.

A predictor class is declared once, with the :func:`register` decorator, under one or
more names; each name may fix some of its hyperparameters (``KDEF-GAq`` is
``KDEF(info="GA", rotation="quat")``). The same declaration makes the class loadable by
:func:`forward_models.load`. Names follow Table 3 of the paper (algorithm - information
set) with the rotation parameterisation letter for density models (``e``, ``q``, ``v``),
e.g. ``KDE-GAv``, ``KDEF-GAEq``, ``LWPR-GA``; plus ``PyBullet`` (the tuned physics
engine), ``Stationary`` and ``Modular``; aliases (Table 4's ``LWPR-Ge``) build the same.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from forward_models.base import BaseForwardModel
from forward_models.io import register_model_class

__all__ = ["aliases", "available", "make", "register", "resolved_params", "spec"]

_T = TypeVar("_T", bound=type[BaseForwardModel])


@dataclass(frozen=True)
class PredictorSpec:
    """A registered name: the class it builds and the hyperparameters the name fixes."""

    name: str
    cls: type[BaseForwardModel]
    fixed: Mapping[str, Any] = field(default_factory=dict)


_SPECS: dict[str, PredictorSpec] = {}
_ALIASES: dict[str, str] = {}


def register(
    names: str | Mapping[str, Mapping[str, Any]],
    *,
    aliases: Mapping[str, str] | None = None,
) -> Callable[[_T], _T]:
    """Class decorator: register a predictor class under ``names``.

    Args:
        names: one name, or ``{name: fixed hyperparameters}`` for a family of variants.
        aliases: ``{alias: name}``, other spellings of registered names.

    Returns:
        The decorator, which returns the class unchanged (now also loadable from a file).

    Raises:
        ValueError: a name is already taken by another class or other fixed parameters,
            a fixed parameter is not one of the class's, or an alias points nowhere.
    """
    variants = {names: {}} if isinstance(names, str) else dict(names)

    def decorate(cls: _T) -> _T:
        valid = set(_param_names(cls))
        for name, fixed in variants.items():
            unknown = sorted(set(fixed) - valid)
            if unknown:
                raise ValueError(f"{name!r} fixes {unknown}, which {cls.__name__} does not take")
            new = PredictorSpec(name, cls, dict(fixed))
            if name in _SPECS and _SPECS[name] != new:
                raise ValueError(f"a predictor named {name!r} is already registered")
            _SPECS[name] = new
        for alias, name in (aliases or {}).items():
            if name not in _SPECS:
                raise ValueError(f"cannot alias {alias!r} to unknown predictor {name!r}")
            _ALIASES[alias] = name
        register_model_class(cls)
        return cls

    return decorate


def _param_names(cls: type) -> list[str]:
    names = getattr(cls, "_param_names", None)
    if names is None:
        raise ValueError(f"{cls.__name__} is not a predictor class (no _param_names)")
    return list(names())


def available() -> list[str]:
    """All registered names, sorted (aliases not included: see :func:`aliases`)."""
    return sorted(_SPECS)


def aliases() -> dict[str, str]:
    """``{alias: registered name}``."""
    return dict(_ALIASES)


def spec(name: str) -> PredictorSpec:
    """The registration of ``name`` (or of the name an alias stands for)."""
    resolved = _ALIASES.get(name, name)
    if resolved not in _SPECS:
        extra = f" (aliases: {sorted(_ALIASES)})" if _ALIASES else ""
        raise ValueError(f"unknown predictor {name!r}; valid: {available()}{extra}")
    return _SPECS[resolved]


def resolved_params(name: str, **kwargs: Any) -> dict[str, Any]:
    """Every hyperparameter ``make(name, **kwargs)`` would build with, defaults included.

    Nothing is built: the class's keyword defaults, then what the name fixes, then
    ``kwargs`` (which :func:`make` would check).
    """
    entry = spec(name)
    defaults = {
        p.name: p.default
        for p in inspect.signature(entry.cls).parameters.values()
        if p.kind is p.KEYWORD_ONLY and p.default is not p.empty
    }
    return {**defaults, **entry.fixed, **kwargs}


def make(name: str, **kwargs: Any) -> BaseForwardModel:
    """A new, unfitted predictor by its paper name; ``kwargs`` set other hyperparameters.

    Returns:
        The registered class's instance (:class:`~forward_models.BaseForwardModel`); its
        hyperparameters are checked against the class's constraints as it is built.

    Raises:
        ValueError: the name is unknown, a keyword is not a hyperparameter of the
            predictor (the valid ones are listed), a keyword contradicts what the name
            fixes (the name that would fit is suggested), a required one is missing, or
            a value breaks its constraint (the message names it and what is allowed).
    """
    entry = spec(name)
    valid = _param_names(entry.cls)
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ValueError(f"{entry.name} has no hyperparameter(s) {unknown}; valid: {sorted(valid)}")
    for key, value in kwargs.items():
        if key in entry.fixed and value != entry.fixed[key]:
            wanted = {**entry.fixed, key: value}
            other = [s.name for s in _SPECS.values() if s.cls is entry.cls and s.fixed == wanted]
            hint = f" (use {other[0]})" if other else ""
            raise ValueError(
                f"{entry.name} uses {key}={entry.fixed[key]!r}; got {key}={value!r}{hint}"
            )
    given = {**entry.fixed, **kwargs}
    signature = inspect.signature(entry.cls)
    missing = [
        p.name
        for p in signature.parameters.values()
        if p.kind is p.KEYWORD_ONLY and p.default is p.empty and p.name not in given
    ]
    if missing:
        raise ValueError(f"{entry.name} needs {', '.join(f'{m}=' for m in missing)}")
    return entry.cls(**given)
