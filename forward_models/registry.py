"""Building predictors by the paper's names: ``forward_models.make("KDEF-GAEq")``.

Each predictor module registers its names at import. Names follow Table 3 of the paper
(algorithm - information set) with the rotation parameterisation letter for density
models (``e``, ``q``, ``v``), e.g. ``KDE-GAv``, ``KDEF-GAEq``, ``LWPR-GA``; plus
``PyBullet`` (the tuned physics engine) and ``Stationary``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["available", "make", "register", "register_alias"]

_FACTORIES: dict[str, Callable[..., Any]] = {}
_ALIASES: dict[str, str] = {}


def register(name: str, factory: Callable[..., Any]) -> None:
    """Register ``factory(**kwargs) -> model`` under ``name``."""
    if name in _FACTORIES and _FACTORIES[name] is not factory:
        raise ValueError(f"a predictor named {name!r} is already registered")
    _FACTORIES[name] = factory


def register_alias(alias: str, name: str) -> None:
    """Let ``make(alias)`` build ``name`` (e.g. Table 4's ``LWPR-Ge`` for ``LWPR-G``)."""
    if name not in _FACTORIES:
        raise ValueError(f"cannot alias {alias!r} to unknown predictor {name!r}")
    _ALIASES[alias] = name


def available() -> list[str]:
    """All registered names, sorted."""
    return sorted(_FACTORIES)


def make(name: str, **kwargs: Any) -> Any:
    """A new, unfitted predictor by its paper name; ``kwargs`` override hyperparameters."""
    name = _ALIASES.get(name, name)
    if name not in _FACTORIES:
        aliases = f" (aliases: {sorted(_ALIASES)})" if _ALIASES else ""
        raise ValueError(f"unknown predictor {name!r}; valid: {available()}{aliases}")
    return _FACTORIES[name](**kwargs)
