"""The paper's reference data: its findings per block, its Table 4 and its hypotheses.

- :data:`PAPER_CLAIMS`: what the paper reports for each of our blocks
  (:data:`evaluation.blocks.EXPERIMENTS`), as :class:`PaperClaim`;
- :func:`paper_table4`: the paper's Table 4 (P1 on real objects), read from the package
  data ``evaluation/paper_table4.csv``; :func:`paper_name` maps our predictor labels to
  its names, :func:`table4_ratio` gives a predictor's error over PhysX's;
- :data:`STATEMENTS`: the hypotheses H1-H3 in the paper's words and what is tested of
  them, with the predictors they name (:data:`H1_MODELS`, :data:`KDEF_G`, ...) and H3's
  allowance over the engine (:data:`MATCH_FACTOR`).

The paper's numbers are on real objects and its engine is PhysX; ours are in simulation
with PyBullet (:data:`evaluation.blocks.ENGINE`), which stands where PhysX does.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources

from evaluation.blocks import ENGINE

__all__ = [
    "H1_MODELS",
    "KDEF_G",
    "KDEF_GA",
    "KDEF_GAE",
    "MATCH_FACTOR",
    "PAPER_CLAIMS",
    "PHYSX",
    "STATEMENTS",
    "PaperClaim",
    "Table4",
    "paper_name",
    "paper_table4",
    "table4_ratio",
]

KDEF_G, KDEF_GA, KDEF_GAE = "KDEF-Gq", "KDEF-GAq", "KDEF-GAEq"
"""The factorised KDE with G, GA and GAE information and Gauss-quaternion rotations: the
paper's best parameterisation in P1 (Section 10.1.1), used in P2/P3."""
H1_MODELS = (KDEF_G, KDEF_GA, KDEF_GAE)
"""The learned predictors H1 compares with the engine on each P1 block."""

MATCH_FACTOR = 1.5
"""H3's "matched the accuracy of the physics simulator": KDEF-GAEq at most this times the
engine's error (beyond the standard errors)."""

PHYSX = "PhysX"
"""The paper's engine, as Table 4 names it."""

Table4 = Mapping[str, Mapping[str, tuple[float, float]]]
"""The paper's Table 4 as :func:`paper_table4` gives it: predictor -> object -> (mean, se)."""

# our label -> the paper's Table 4 name: our LWPR is the paper's Euler LWPR, PyBullet
# stands where the paper's PhysX does
_PAPER_NAMES = {
    ENGINE: PHYSX,
    "LWPR-G": "LWPR-Ge",
    "LWPR-GA": "LWPR-GAe",
    "LWPR-GAE": "LWPR-GAEe",
}


@dataclass(frozen=True)
class PaperClaim:
    """What the paper reports for one of our blocks.

    Attributes:
        experiment: our block's name (:data:`evaluation.blocks.EXPERIMENTS`).
        source: where in the paper (figure, table, section).
        conditions: the paper's objects, sizes and world for it.
        claim: what the paper states, in short.
        table4_object: the Table 4 column beside our rows, if the paper gives numbers.
    """

    experiment: str
    source: str
    conditions: str
    claim: str
    table4_object: str | None = None


_P1_SOURCE = "Table 4, Fig. 10, Section 10.1.1"
_P1_CONDITIONS = (
    "real {obj}, {n_train} training / {n_test} test pushes, 10-fold cross-validation; "
    "PhysX tuned per object by a 5 x 5 x 5 grid search (Table 2)"
)
_P1_CLAIM = (
    "the learned models almost always beat the physics engine, with about one third of "
    "its error; A or E give no advantage in interpolation"
)
_P1U_CLAIM = PaperClaim(
    "P1U-upright",
    "Fig. 11, Fig. 12, Sections 10.1 and 10.1.1",
    "simulated cylinder on a non-planar surface, 900 training / 100 test pushes from two "
    "starting positions (upright and on its side); only KDEF-GA with the Gauss-quaternion "
    "parameterisation, no numbers in Table 4",
    "the approach also learns predictive models of a cylinder in a variety of starting "
    "positions on an uneven surface: KDEF-GA correctly predicts both starting "
    "orientations over 150 steps, including flipping the object up and its rolling away "
    "once the finger loses contact",
)
_P2_CLAIM = PaperClaim(
    "P2",
    "Fig. 14, Fig. 15, Section 10.2.1",
    "L-shaped flap, 900 training pushes from one side, 100 test pushes from the other; "
    "simulation and real (the figure gives no numbers in the text)",
    "in simulation A or AE do not help KDE or LWPR, while KDEF's error falls "
    "significantly with them; KDEF-G lets the finger pass through the flap, KDEF-GA "
    "moves it but into the table, KDEF-GAE slides it along the table; on real objects "
    "the learned predictors slightly beat the engine",
)
_P3_CLAIM = PaperClaim(
    "P3",
    "Fig. 16, Fig. 17, Section 10.3.1 (P3.A)",
    "polyflap 900 training pushes, box 200 test pushes; simulation and real",
    "shape transfer occurs only with contact information and factoring (KDEF-GA, "
    "KDEF-GAE); global-only learners let the finger pass through the box; only "
    "KDEF-GAE is physically plausible, and KDEF-GAE matched the physics engine's "
    "accuracy",
)

PAPER_CLAIMS: dict[str, PaperClaim] = {
    **{
        f"P1-{obj}": PaperClaim(
            f"P1-{obj}",
            _P1_SOURCE,
            _P1_CONDITIONS.format(obj=obj, n_train=n_train, n_test=n_test),
            _P1_CLAIM,
            table4_object=obj,
        )
        for obj, n_train, n_test in (("polyflap", 700, 90), ("box", 400, 50), ("cylinder", 200, 25))
    },
    "P1U-upright": _P1U_CLAIM,
    "P1U-side": replace(_P1U_CLAIM, experiment="P1U-side"),
    "P2": _P2_CLAIM,
    "P2-ideal": replace(_P2_CLAIM, experiment="P2-ideal"),
    "P3": _P3_CLAIM,
    "P3-ideal": replace(_P3_CLAIM, experiment="P3-ideal"),
    "P3B": PaperClaim(
        "P3B",
        "Fig. 16, Fig. 17, Section 10.3.1 (P3.B)",
        "box 100 + cylinder 100 training pushes, double cylinder 100 test pushes; real",
        "KDEF-GAE slides the double cylinder along the table where KDEF-G and KDEF-GA sink "
        "it into the table; no other learner transfers; KDEF-GAE matched the physics "
        "engine's accuracy",
    ),
}
"""The paper's findings per block, beside which the report puts ours (an ideal block
shares its realistic twin's; the convergence block has none)."""

STATEMENTS = {
    "H1": (
        "a modular learning approach can outperform physics engines for prediction of "
        "rigid body motion (Section 9.1.1; found with about one third of the engine's "
        "error, Section 10.1.1, Table 4, Fig. 10). Tested: each of "
        f"{', '.join(H1_MODELS)} below {ENGINE} on each P1 object with rows (P1-polyflap, "
        "P1-box, P1-cylinder; realistic world)"
    ),
    "H2": (
        "learned predictions can be transferred to novel actions (Section 9.1.2; "
        "factoring exploits the contact information, Section 10.2.1, Fig. 14). Tested: "
        f"{KDEF_GAE} < {KDEF_GA} < {KDEF_G} in P2 (realistic world)"
    ),
    "H3": (
        "learned predictions can be transferred to novel shapes (Section 9.1.3; only "
        "factoring plus contact information transfers, and KDEF-GAE matched the physics "
        "engine, Section 10.3.1, Fig. 16). Tested in P3 (P3.A) and P3B (realistic world): "
        f"{KDEF_GAE} and {KDEF_GA} below {KDEF_G}, and {KDEF_GAE} at most "
        f"{MATCH_FACTOR:g} x {ENGINE}'s error"
    ),
}
"""Each hypothesis in the paper's words, where it stands, and what is tested of it (H3's
allowance reads :data:`MATCH_FACTOR`)."""


def paper_table4() -> dict[str, dict[str, tuple[float, float]]]:
    """The paper's Table 4 (P1, real objects): predictor -> object -> (E_av^norm, se).

    Read from ``evaluation/paper_table4.csv`` (package data). Objects: ``polyflap``,
    ``box``, ``cylinder``; predictors as the paper names them (``PhysX`` its engine).
    """
    text = resources.files("evaluation").joinpath("paper_table4.csv").read_text()
    reader = csv.DictReader(line for line in text.splitlines() if line and line[0] != "#")
    names = reader.fieldnames or []
    objects = [c[: -len("_mean")] for c in names if c.endswith("_mean")]
    return {
        row["predictor"]: {o: (float(row[f"{o}_mean"]), float(row[f"{o}_se"])) for o in objects}
        for row in reader
    }


def paper_name(model: str) -> str:
    """The paper's name of our predictor ``model`` (``PyBullet`` -> ``PhysX``, ...)."""
    return _PAPER_NAMES.get(model, model)


def table4_ratio(table4: Table4, model: str, obj: str) -> float | None:
    """The paper's Table 4 error of ``model`` on ``obj`` over PhysX's, or ``None``.

    Args:
        table4: :func:`paper_table4`'s table.
        model: our predictor's label (read through :func:`paper_name`).
        obj: a Table 4 object (``"polyflap"``, ``"box"``, ``"cylinder"``).
    """
    paper = table4.get(paper_name(model), {}).get(obj)
    physx = table4.get(PHYSX, {}).get(obj)
    return None if paper is None or physx is None else paper[0] / physx[0]
