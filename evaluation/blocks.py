"""The catalogue of experiment blocks: what each block trains and tests on, in which world.

A *block* is one of the paper's experiments on one object in one world (:data:`EXPERIMENTS`,
in the order of the tables); a *group* is the paper's experiment it belongs to
(:data:`GROUPS`: ``"P1"`` stands for its three objects). Everything that names, orders or
titles a block (the runner, the report, the figures, the seeds and planning commands)
reads it from here:

- ``P1-polyflap``, ``P1-box``, ``P1-cylinder``: action interpolation, cross-validated over
  one pool of pushes (the polyflap's are the paper's forward pushes, which tip it or slide
  it);
- ``P1U-upright``, ``P1U-side``: the same for the cylinder on uneven ground (a ramp and
  bumps), started upright and on its side;
- ``P2``: action transfer, the polyflap (the paper's L) trained on its forward pushes
  (``push_side="forward"``: over the base onto the upright, which may tip it), tested on
  its backward ones (onto the upright's outer face: the base cannot pass through the
  table, so it never tips);
- ``P3``: shape transfer, trained on the polyflap's forward pushes, tested on the box
  (P3.A);
- ``P3B``: shape transfer, trained on the box and the upright cylinder, tested on the
  double cylinder;
- ``P2-ideal``, ``P3-ideal``: P2 and P3 in the ideal world, a noise-free check of the
  learned models (the engine is left out there: it *is* the world);
- ``P1C-box``: the convergence curve, fold 0 of ``P1-box`` with growing training sets.

Every block but the ideal twins runs in the realistic world (the engine knows only the
nominal object, as the paper's knew only a model of the real one).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "DEFAULT_EXPERIMENTS",
    "ENGINE",
    "EXPERIMENTS",
    "GROUPS",
    "GROUP_TITLES",
    "IDEAL",
    "ORACLE",
    "REALISTIC",
    "Experiment",
    "block",
    "expand_experiments",
    "ordered",
]

ENGINE = "PyBullet"
"""Label of the tuned physics engine's row (the paper's PhysX); left out of the ideal
blocks, where it is the world."""
ORACLE = "oracle"
"""Label of the oracle row: the world's own physics from a predictor's information."""

REALISTIC, IDEAL = "realistic", "ideal"
"""The two worlds (the push envs' ``reality``)."""

GROUP_TITLES = {
    "P1": "P1 action interpolation",
    "P1U": "P1 on uneven terrain (cylinder)",
    "P2": "P2 action transfer",
    "P3": "P3.A shape transfer",
    "P3B": "P3.B shape transfer",
    "P1C": "P1 convergence",
}
"""The paper's experiments, as headings."""


@dataclass(frozen=True)
class Experiment:
    """One block: where the training and the test pushes come from, in which world.

    Attributes:
        name: the block's name, e.g. ``"P1-box"``.
        subtitle: what the block is within its group, e.g. ``"box, realistic world"``.
        train_env: push env id(s); several: the training pushes are split between them.
        test_env: push env id of the test pushes.
        train_kwargs: ``gym.make`` keywords of the training pushes (world, side, ...).
        test_kwargs: those of the test pushes.
        same_pool: the test pushes are folds of the training pool (cross-validated).
        data: the block whose pushes this one uses (``None``: its own).
        curve: a convergence curve over growing training sets (fold 0 only).
        select_from: the P1 block whose model selection this block reuses (the paper
            chose in P1 and reused in P2/P3); ``None``: it selects on its own pushes.
    """

    name: str
    subtitle: str
    train_env: str | tuple[str, ...]
    test_env: str
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    test_kwargs: dict[str, Any] = field(default_factory=dict)
    same_pool: bool = False
    data: str | None = None
    curve: bool = False
    select_from: str | None = None

    @property
    def group(self) -> str:
        """The paper's experiment: ``"P1"``, ``"P1U"``, ``"P1C"``, ``"P2"``, ...."""
        return self.name.split("-")[0]

    @property
    def world(self) -> str:
        """``"realistic"`` or ``"ideal"`` (the push envs' ``reality``)."""
        return str(self.test_kwargs.get("reality", IDEAL))

    @property
    def data_name(self) -> str:
        """Name of the block whose pushes (files) this block uses."""
        return self.data or self.name

    @property
    def title(self) -> str:
        """One line for logs and pictures: ``"P1 action interpolation: box, realistic world"``."""
        return f"{GROUP_TITLES.get(self.group, self.group)}: {self.subtitle}"

    @property
    def heading(self) -> str:
        """A heading naming the block: ``"P1-box: P1 action interpolation, box, realistic world"``."""
        return f"{self.name}: {GROUP_TITLES.get(self.group, self.group)}, {self.subtitle}"

    @property
    def p1_object(self) -> str | None:
        """The object of a P1 action-interpolation block (``"P1-box"`` -> ``"box"``), else ``None``."""
        if self.group != "P1":
            return None
        return self.name.split("-", 1)[1]


_REALISTIC: dict[str, Any] = {"reality": REALISTIC}
_IDEAL: dict[str, Any] = {"reality": IDEAL}


def _p1(obj: str, env: str, side: str | None = None) -> Experiment:
    kwargs = _REALISTIC if side is None else {"push_side": side, **_REALISTIC}
    what = obj if side is None else f"{obj}, {side} pushes"
    return Experiment(
        f"P1-{obj}", f"{what}, realistic world", env, env, kwargs, kwargs, same_pool=True
    )


def _p1u(orientation: str) -> Experiment:
    kwargs = {"terrain": "uneven", "orientation": orientation, **_REALISTIC}
    start = "upright" if orientation == "upright" else f"on its {orientation}"
    return Experiment(
        f"P1U-{orientation}",
        f"started {start}, realistic world",
        "PushCylinder-v0",
        "PushCylinder-v0",
        kwargs,
        kwargs,
        same_pool=True,
        select_from="P1-cylinder",
    )


def _transfer(
    name: str,
    what: str,
    train_env: str | tuple[str, ...],
    test_env: str,
    world: dict[str, Any],
    select_from: str,
    train: Mapping[str, Any] | None = None,
    test: Mapping[str, Any] | None = None,
) -> Experiment:
    return Experiment(
        name,
        f"{what}, {world['reality']} world",
        train_env,
        test_env,
        {**(train or {}), **world},
        {**(test or {}), **world},
        select_from=select_from,
    )


_P2 = "polyflap (L), forward -> backward pushes"
_P2_SIDES = ({"push_side": "forward"}, {"push_side": "backward"})
_P3 = "polyflap (forward pushes) -> box"
_P3_SIDE = {"push_side": "forward"}
EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _p1("polyflap", "PushPolyflap-v0", "forward"),
        _p1("box", "PushBox-v0"),
        _p1("cylinder", "PushCylinder-v0"),
        _p1u("upright"),
        _p1u("side"),
        _transfer(
            "P2", _P2, "PushPolyflap-v0", "PushPolyflap-v0", _REALISTIC, "P1-polyflap", *_P2_SIDES
        ),
        _transfer(
            "P2-ideal", _P2, "PushPolyflap-v0", "PushPolyflap-v0", _IDEAL, "P1-polyflap", *_P2_SIDES
        ),
        _transfer("P3", _P3, "PushPolyflap-v0", "PushBox-v0", _REALISTIC, "P1-polyflap", _P3_SIDE),
        _transfer(
            "P3-ideal", _P3, "PushPolyflap-v0", "PushBox-v0", _IDEAL, "P1-polyflap", _P3_SIDE
        ),
        _transfer(
            "P3B",
            "box + cylinder -> double cylinder",
            ("PushBox-v0", "PushCylinder-v0"),
            "PushDoubleCylinder-v0",
            _REALISTIC,
            "P1-box",
        ),
        Experiment(
            "P1C-box",
            "box, one fold, growing training sets, realistic world",
            "PushBox-v0",
            "PushBox-v0",
            _REALISTIC,
            _REALISTIC,
            same_pool=True,
            data="P1-box",
            curve=True,
            select_from="P1-box",
        ),
    )
}
"""Every block, in the order of the tables."""

GROUPS: dict[str, tuple[str, ...]] = {}
for _name, _exp in EXPERIMENTS.items():
    GROUPS[_exp.group] = (*GROUPS.get(_exp.group, ()), _name)
"""The paper's experiments and their blocks: ``"P1"`` -> the three P1 objects, ...."""

DEFAULT_EXPERIMENTS: tuple[str, ...] = tuple(EXPERIMENTS)
"""What the runner runs unless told: every block."""


def block(name: str) -> Experiment:
    """The block ``name`` of :data:`EXPERIMENTS`.

    Raises:
        ValueError: for a name that is not a block, listing the valid ones.
    """
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ValueError(f"unknown block {name!r}; valid: {list(EXPERIMENTS)}") from None


def expand_experiments(names: Iterable[str]) -> tuple[str, ...]:
    """Block names of ``names``: a block stays itself, a group gives all its blocks.

    ``"P2"`` is the realistic block (``"P2-ideal"`` its twin); ``"P1"`` gives the three
    P1 objects.

    Raises:
        ValueError: for a name that is neither, listing the valid ones.
    """
    out: list[str] = []
    unknown = []
    for name in names:
        if name in EXPERIMENTS:
            out.append(name)
        elif name in GROUPS:
            out += GROUPS[name]
        else:
            unknown.append(name)
    if unknown:
        valid = list(dict.fromkeys([*EXPERIMENTS, *GROUPS]))
        raise ValueError(f"unknown experiments {unknown}; valid: {valid}")
    return tuple(dict.fromkeys(out))


def ordered(names: Iterable[str]) -> list[str]:
    """Block names without repeats, in the catalogue's order.

    Raises:
        ValueError: for a name that is not a block.
    """
    unique = list(dict.fromkeys(names))
    for name in unique:
        block(name)
    rank = {b: i for i, b in enumerate(EXPERIMENTS)}
    return sorted(unique, key=rank.__getitem__)
