"""The ``report`` subcommand of ``python -m evaluation``: REPORT.md and figures of a table.

``python -m evaluation report --table results/quick/table.csv`` reads a finished run's
``table.csv`` (:func:`evaluation.results.read_table`), draws its figures
(:func:`evaluation.figures.write_figures`) and writes ``REPORT.md``
(:func:`evaluation.report.write_report`) beside it, then prints the verdicts on H1-H3.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from evaluation.report import DEFAULT_WORLD, write_report
from evaluation.results import read_table
from evaluation.verdicts import hypothesis_verdicts

__all__ = ["add_report_parser", "report_main"]


def add_report_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand to the subparsers ``sub``."""
    cmd = sub.add_parser(
        "report", help="REPORT.md of a table.csv: ours beside the paper's, verdicts on H1-H3"
    )
    cmd.add_argument("--table", required=True, help="a run's table.csv")
    cmd.add_argument("--out", help="where REPORT.md goes (default: the table's folder)")
    cmd.add_argument("--title", help="the report's heading (default: names the table)")
    cmd.add_argument("--world", default=DEFAULT_WORLD, help="what world the rows come from")
    cmd.add_argument("--models", nargs="+", help="the predictors expected in every block, in order")
    cmd.add_argument("--z", type=float, default=2.0, help="standard errors a difference needs")
    cmd.add_argument(
        "--no-figures", action="store_true", help="skip the figures (evaluation.figures)"
    )


def report_main(args: argparse.Namespace) -> None:
    """Run the ``report`` subcommand: write the figures and REPORT.md, print the verdicts."""
    table = Path(args.table)
    rows = read_table(table)
    out = Path(args.out or table.parent)
    figures: list[Path] = []
    if not getattr(args, "no_figures", False):
        from evaluation.figures import write_figures  # matplotlib: only when drawing

        figures = list(write_figures(rows, out).values())
    path = write_report(
        rows,
        out,
        title=args.title or f"Results of {table}",
        world=args.world,
        expected_models=args.models,
        z=args.z,
        figures=figures,
    )
    for v in hypothesis_verdicts(rows, z=args.z).values():
        print(f"{v.name}: {v.verdict}")
    print(f"report in {path}")
