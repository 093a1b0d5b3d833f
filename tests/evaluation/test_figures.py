"""The figures of a run's rows (evaluation.figures), on hand-made rows."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from rows import result_row

import evaluation.oracle  # noqa: F401  (registers the "oracle" predictor)
import forward_models
from evaluation import figures
from evaluation.figures import (
    DPI,
    ModelLabel,
    block_bars,
    convergence_plot,
    convergence_series,
    information_plot,
    information_series,
    parse_label,
    transfer_bars,
    transfer_plot,
    write_figures,
)
from evaluation.results import ResultRow

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def row(
    experiment: str, model: str, norm: float, se: float = 0.01, n_train: int = -1, pen: float = 0.0
) -> ResultRow:
    return result_row(experiment, model, norm, se, n_train, pen, n_pushes=10)


def assert_png(path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000


def p1_rows(block: str = "P1-box") -> list[ResultRow]:
    return [
        row(block, "KDEF-Gq", 0.20),
        row(block, "KDEF-GAq", 0.18),
        row(block, "KDEF-GAEq", 0.19),
        row(block, "KDE-GAe", 0.25, 0.02),
        row(block, "LWPR-G", 0.30),
        row(block, "LWPR-GAE", 0.35),
        row(block, "KDEF-GAq-mean", 0.17),  # a variant: no line of its own
        row(block, "Stationary", 1.0),
        row(block, "PyBullet", 0.22),
        row(block, "oracle", 0.10),
    ]


def transfer_rows(block: str = "P2") -> list[ResultRow]:
    return [
        row(block, "LWPR-GA", 0.7, pen=0.5),
        row(block, "KDEF-GAEq", 0.4, pen=0.05),
        row(block, "KDEF-Gq", 0.6, pen=0.8),
        row(block, "oracle", 0.1),
        row(block, "KDE-Gq", 0.65, pen=0.7),
        row(block, "PyBullet", 0.2, pen=0.02),
        row(block, "KDEF-GAq", 0.5, pen=0.4),
        row(block, "Stationary", 1.0),
    ]


def convergence_rows() -> list[ResultRow]:
    return [
        *(row("P1C-box", "KDEF-GAq", 0.3 * (25 / n) ** 0.3, n_train=n) for n in (200, 25, 50, 100)),
        *(row("P1C-box", "LWPR-G", 0.5 * (25 / n) ** 0.2, n_train=n) for n in (25, 50, 100, 200)),
        *(row("P1C-box", "PyBullet", 0.25, n_train=n) for n in (25, 100)),
        row("P1C-box", "oracle", 0.08),  # no n_train: a floor, not a line
    ]


# --- labels --------------------------------------------------------------------------


def test_parse_label_of_every_registered_predictor():
    names = forward_models.available()
    parsed = {name: parse_label(name) for name in names}
    learned = {name: p for name, p in parsed.items() if p is not None}
    others = {"PyBullet", "Stationary", "Modular", "oracle"}
    assert {n for n in names if parsed[n] is None} == others
    # 3 x 3 x 3 of KDE and KDEF, LWPR's three; beyond the paper PE's three, Hybrid's two
    assert len(learned) == 21 + 3 + 2
    for name, label in learned.items():
        # the label reads back as the name, and each part is one of the known ones
        rotation = label.rotation or ""
        assert f"{label.algorithm}-{label.info}{rotation}" == name
        assert label.algorithm in figures.ALGORITHMS and label.info in figures.INFOS
        assert (label.rotation is None) == (label.algorithm in ("LWPR", "PE", "Hybrid"))
    assert {(p.algorithm, p.rotation) for p in learned.values()} == {
        *((a, r) for a in ("KDE", "KDEF") for r in "eqv"),
        ("LWPR", None),
        ("PE", None),
        ("Hybrid", None),
    }
    assert parse_label("PE-GAq") is None and parse_label("Hybrid-Ge") is None


@pytest.mark.parametrize(
    ("label", "expected"),
    [
        ("KDE-GAEe", ModelLabel("KDE", "GAE", "e")),
        ("KDEF-Gq", ModelLabel("KDEF", "G", "q")),
        ("KDEF-GAv", ModelLabel("KDEF", "GA", "v")),
        ("KDE-Gv", ModelLabel("KDE", "G", "v")),
        ("LWPR-GAE", ModelLabel("LWPR", "GAE", None)),
        ("LWPR-G", ModelLabel("LWPR", "G", None)),
        ("LWPR-GAe", ModelLabel("LWPR", "GA", "e")),  # the paper's name of our LWPR-GA
        ("PyBullet", None),
        ("Stationary", None),
        ("Modular", None),
        ("oracle", None),
        ("KDEF-GAq-mean", None),  # a variant
        ("KDEF-GA", None),  # a KDE without its rotation
        ("KDEF-GAx", None),
        ("kdef-gaq", None),
    ],
)
def test_parse_label(label, expected):
    assert parse_label(label) == expected


# --- P1: error by information --------------------------------------------------------


def test_information_series_puts_each_row_at_its_information():
    series = information_series(p1_rows() + p1_rows("P1-cylinder"), "P1-box")
    assert list(series) == [("KDE", "e"), ("KDEF", "q"), ("LWPR", None)]
    norm, se = series["KDEF", "q"]
    np.testing.assert_allclose(norm, [0.20, 0.18, 0.19])
    np.testing.assert_allclose(se, [0.01, 0.01, 0.01])
    norm, se = series["KDE", "e"]
    assert np.isnan(norm[0]) and norm[1] == 0.25 and se[1] == 0.02 and np.isnan(norm[2])
    np.testing.assert_allclose(series["LWPR", None][0], [0.30, np.nan, 0.35])
    assert information_series(p1_rows(), "P1-polyflap") == {}


def test_information_plot_writes_one_panel_per_p1_object(tmp_path):
    rows = p1_rows("P1-polyflap") + p1_rows() + p1_rows("P1-cylinder") + transfer_rows()
    path = information_plot(rows, tmp_path / "sub" / "info.png")
    assert path == tmp_path / "sub" / "info.png"
    assert_png(path)
    one = information_plot(p1_rows(), tmp_path / "one.png")
    assert one is not None and one.stat().st_size < path.stat().st_size
    assert plt.get_fignums() == []  # nothing left open


def test_information_plot_without_p1_learned_rows_writes_nothing(tmp_path):
    assert information_plot(transfer_rows(), tmp_path / "a.png") is None
    engine_only = [r for r in p1_rows() if parse_label(r.model) is None]
    assert information_plot(engine_only + p1_rows("P1U-side"), tmp_path / "b.png") is None
    assert information_plot(p1_rows("P2-ideal"), tmp_path / "c.png") is None
    assert not list(tmp_path.iterdir())


# --- transfer bars -------------------------------------------------------------------


def test_transfer_bars_are_grouped_by_algorithm_then_information():
    bars = transfer_bars(transfer_rows() + p1_rows(), "P2")
    assert [(g, m) for g, m, *_ in bars] == [
        ("KDE-q", "KDE-Gq"),
        ("KDEF-q", "KDEF-Gq"),
        ("KDEF-q", "KDEF-GAq"),
        ("KDEF-q", "KDEF-GAEq"),
        ("LWPR", "LWPR-GA"),
        ("PyBullet", "PyBullet"),
        ("oracle", "oracle"),
    ]
    assert bars[3][2:] == (0.4, 0.01, 0.05)
    nan = [row("P3", "KDEF-Gq", float("nan")), row("P3", "PyBullet", 0.2)]
    assert [m for _, m, *_ in transfer_bars(nan, "P3")] == ["PyBullet"]


def test_transfer_plot_writes_the_block_and_nothing_without_rows(tmp_path):
    rows = transfer_rows() + transfer_rows("P3-ideal")
    for block in ("P2", "P3-ideal"):
        path = transfer_plot(rows, block, tmp_path / f"{block}.png")
        assert path == tmp_path / f"{block}.png"
        assert_png(path)
    assert transfer_plot(rows, "P3B", tmp_path / "P3B.png") is None
    stationary = [row("P3B", "Stationary", 1.0)]
    assert transfer_plot(stationary, "P3B", tmp_path / "P3B.png") is None
    assert not (tmp_path / "P3B.png").exists()
    assert plt.get_fignums() == []


# --- convergence ---------------------------------------------------------------------


def test_convergence_series_sorts_by_training_size():
    series = convergence_series(convergence_rows() + p1_rows(), "P1C-box")
    assert list(series) == ["KDEF-GAq", "LWPR-G", "PyBullet"]  # the oracle has no size
    n_train, norm, se = series["KDEF-GAq"]
    assert n_train.tolist() == [25, 50, 100, 200]
    np.testing.assert_allclose(norm, [0.3 * (25 / n) ** 0.3 for n in (25, 50, 100, 200)])
    assert np.all(np.diff(norm) < 0) and se.shape == (4,)
    assert series["PyBullet"][0].tolist() == [25, 100]
    assert convergence_series(p1_rows(), "P1C-box") == {}


def test_convergence_plot_writes_the_curves_and_nothing_without_them(tmp_path):
    path = convergence_plot(convergence_rows() + p1_rows(), tmp_path / "conv.png")
    assert path == tmp_path / "conv.png"
    assert_png(path)
    assert convergence_plot(p1_rows() + transfer_rows(), tmp_path / "none.png") is None
    unsized = [row("P1C-box", "KDEF-GAq", 0.3), row("P1C-box", "oracle", 0.1)]
    assert convergence_plot(unsized, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


# --- every figure --------------------------------------------------------------------


def test_write_figures_writes_what_the_rows_give(tmp_path):
    rows = p1_rows() + transfer_rows() + transfer_rows("P2-ideal") + convergence_rows()
    written = write_figures(rows, tmp_path)
    assert list(written) == ["information", "convergence", "P2", "P2-ideal"]
    assert written["P2-ideal"] == tmp_path / "P2-ideal_transfer.png"
    for path in written.values():
        assert_png(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written.values())
    assert write_figures(transfer_rows("P1U-side"), tmp_path / "empty") == {}


def test_write_figures_refuses_a_row_of_an_unknown_block(tmp_path):
    with pytest.raises(ValueError, match="unknown block 'P1'; valid: "):
        write_figures(p1_rows() + p1_rows("P1"), tmp_path)


# --- one block's bars ----------------------------------------------------------------


def _png_size(path) -> tuple[int, int]:
    header = path.read_bytes()[16:24]  # IHDR: width, height as big-endian uint32
    return int.from_bytes(header[:4], "big"), int.from_bytes(header[4:], "big")


def _renamed(rows: list[ResultRow], i: int) -> list[ResultRow]:
    return [dataclasses.replace(r, model=f"{r.model} #{i}") for r in rows]


def test_block_bars_draws_the_rows_of_one_block(tmp_path):
    rows = p1_rows() + transfer_rows()
    path = block_bars(rows, "P2", tmp_path / "sub" / "P2.png")
    assert path == tmp_path / "sub" / "P2.png"
    assert_png(path)
    # 6.4 x 3.2 inches at least, 0.45 inch per bar beyond: the PNG's width and height
    wide = block_bars(
        [r for i in range(2) for r in _renamed(transfer_rows(), i)], "P2", tmp_path / "wide.png"
    )
    assert _png_size(path) == (768, 384) and _png_size(wide) == (round(0.45 * 16 * DPI), 384)
    assert plt.get_fignums() == []
    with pytest.raises(ValueError, match="no rows of block 'P3'"):
        block_bars(rows, "P3", tmp_path / "P3.png")
    with pytest.raises(ValueError, match="unknown block 'P4'"):
        block_bars(rows, "P4", tmp_path / "P4.png")
    assert sorted(p.name for p in tmp_path.rglob("*.png")) == ["P2.png", "wide.png"]


def _drawn(monkeypatch, draw):
    """The figure ``draw()`` saves, kept for a look at its artists."""
    from evaluation import transfer_figure

    kept = []

    def keep(fig, path):
        kept.append(fig)
        return Path(path)

    monkeypatch.setattr(transfer_figure, "save", keep)
    draw()
    (fig,) = kept
    return fig


def test_transfer_plot_marks_zero_bars_stationary_and_kept_still_rows(tmp_path, monkeypatch):
    import dataclasses

    rows = transfer_rows()
    rows[0] = dataclasses.replace(rows[0], kept_still_fraction=0.83)  # LWPR-GA
    rows[1] = dataclasses.replace(rows[1], penetration_fraction=0.0)  # KDEF-GAEq
    fig = _drawn(monkeypatch, lambda: transfer_plot(rows, "P2", tmp_path / "p2.png"))
    ax_norm, ax_pen = fig.axes[:2]
    notes = [t.get_text() for t in ax_norm.texts]
    assert notes == ["kept still 83%"]  # only the row kept still at half its steps or more
    stationary = [ln for ln in ax_norm.get_lines() if ln.get_label() == "Stationary"]
    assert len(stationary) == 1 and stationary[0].get_ydata()[0] == 1.0
    assert "Stationary" in [t.get_text() for t in ax_norm.get_legend().get_texts()]
    # the zero-penetration bar is a visible line at zero with its value, the others not
    zeros = [ln for ln in ax_pen.get_lines() if np.allclose(ln.get_ydata(), 0.0)]
    assert len(zeros) == 2  # KDEF-GAEq, and the oracle's zero
    assert sorted(t.get_text() for t in ax_pen.texts) == ["0", "0"]


def test_the_convergence_plot_says_how_the_engine_was_tuned(tmp_path, monkeypatch):
    kept = []
    monkeypatch.setattr(figures, "save", lambda fig, path: kept.append(fig) or Path(path))
    convergence_plot(convergence_rows(), tmp_path / "c.png")
    labels = [t.get_text() for t in kept[0].legends[0].get_texts()]
    assert "PyBullet (grid-tuned on each training set)" in labels
