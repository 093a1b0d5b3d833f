"""The command line, ``python -m evaluation <command>``: one parser per command.

``run`` (the experiments, :func:`evaluation.runner.run`), ``seeds`` (a block over collection
seeds, :func:`evaluation.seeds.run_seeds`), ``plan`` (the closed-loop planning benchmark,
:func:`evaluation.planning.run_plan`), ``report`` (REPORT.md of a table) and ``project``
(a preset's wall time, :func:`evaluation.projection.project`).

A bad argument is answered with one line that names it and the valid values, and exit
status 2, before any push is collected; Ctrl-C ends with a line saying that the finished
results are saved and the same command resumes.
"""

from __future__ import annotations

import argparse
import errno
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["build_parser", "main"]


def _add_run(sub: argparse._SubParsersAction) -> None:
    from evaluation.blocks import DEFAULT_EXPERIMENTS, EXPERIMENTS, GROUPS
    from evaluation.executors import EXECUTORS
    from evaluation.presets import PRESETS

    cmd = sub.add_parser("run", help=f"the experiments {' '.join(GROUPS)}: table, plots, pictures")
    cmd.add_argument(
        "--preset",
        default="quick",
        choices=list(PRESETS),
        help="sizes, predictors and their settings: tiny (a smoke test), quick (every "
        "block on small sizes, minutes on two cores), paper (the paper's sizes, 10-fold "
        "cross-validation in P1, every Table 3 predictor); default: quick",
    )
    cmd.add_argument(
        "--experiments",
        nargs="+",
        default=list(DEFAULT_EXPERIMENTS),
        choices=list(dict.fromkeys([*EXPERIMENTS, *GROUPS])),
        metavar="NAME",
        help="blocks or groups to run: a group (P1, P1U, P1C, P2, P3, P3B) stands for its "
        f"blocks; P2 and P3 are realistic, P2-ideal and P3-ideal their twins; blocks: "
        f"{' '.join(EXPERIMENTS)} (default: all)",
    )
    cmd.add_argument(
        "--models",
        nargs="+",
        default=None,
        metavar="LABEL",
        help="only these predictors: the preset's own where it runs them, any other "
        "registered one or variant (KDEF-GAq-mean) wherever its default list runs; oracle: "
        "the world's own physics",
    )
    cmd.add_argument("--out", default="results", help="results directory (default: results)")
    cmd.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the pushes: training k, test k+1, the i-th of several training "
        "objects k+2+i; its datasets go to <out>/<preset>/seed<k>/ (default: 0)",
    )
    cmd.add_argument(
        "--workers",
        type=int,
        default=2,
        help="processes for collecting pushes and running the jobs (the CPUs of a local "
        "Ray); the results do not depend on it (default: 2)",
    )
    cmd.add_argument(
        "--executor",
        default="local",
        choices=list(EXECUTORS),
        help="where the jobs run: local (a process pool of --workers) or ray (a Ray "
        "cluster at --address, else a local Ray; needs the ray extra); default: local",
    )
    cmd.add_argument(
        "--address", default=None, help="the Ray cluster's address (with --executor ray)"
    )
    cmd.add_argument("--no-pictures", action="store_true", help="skip the rendered pictures")


def _run(args: argparse.Namespace) -> None:
    from evaluation.runner import run

    run(
        args.preset,
        experiments=tuple(args.experiments),
        models=args.models,
        out=args.out,
        seed=args.seed,
        workers=args.workers,
        executor=args.executor,
        address=args.address,
        pictures=not args.no_pictures,
    )


def _add_seeds(sub: argparse._SubParsersAction) -> None:
    from evaluation.seeds import DEFAULT_MODELS, EXPERIMENTS

    cmd = sub.add_parser(
        "seeds", help="one block (P1 of an object, P2, P3) over several collection seeds"
    )
    cmd.add_argument(
        "--experiment",
        default="P1-box",
        choices=list(EXPERIMENTS),
        help="the block: P1 of an object (default: P1-box), P2 (polyflap, forward -> "
        "backward pushes) or P3 (polyflap's forward pushes -> box)",
    )
    cmd.add_argument("--reality", default="realistic", choices=["ideal", "realistic"])
    cmd.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    cmd.add_argument(
        "--train", type=int, help="training pushes (default: the paper's P1 size; P2/P3: 400)"
    )
    cmd.add_argument(
        "--test", type=int, help="test pushes (default: the paper's P1 size; P2/P3: 50)"
    )
    cmd.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    cmd.add_argument("--out", default="results/seeds", help="results folder")
    cmd.add_argument("--workers", type=int, default=2, help="processes (collection, jobs)")


def _seeds(args: argparse.Namespace) -> None:
    from evaluation.seeds import default_sizes, run_seeds

    n_train, n_test = default_sizes(args.experiment)
    n_train, n_test = args.train or n_train, args.test or n_test
    run_seeds(
        args.experiment,
        args.reality,
        args.seeds,
        n_train=n_train,
        n_test=n_test,
        models=args.models,
        out=args.out,
        workers=args.workers,
    )
    folder = Path(args.out) / f"{args.experiment}_{args.reality}_{n_train}x{n_test}"
    print((folder / "table.md").read_text())


def _add_plan(sub: argparse._SubParsersAction) -> None:
    from evaluation.planning import DEFAULT_MODELS, PLAN_PRESETS, PLANNERS
    from push_envs import ENV_OF_OBJECT
    from push_envs.cone import PUSH_SIDES

    cmd = sub.add_parser("plan", help="the closed-loop planning benchmark (push to a goal)")
    cmd.add_argument(
        "--object", default="box", choices=list(ENV_OF_OBJECT), help="the object pushed"
    )
    cmd.add_argument(
        "--reality",
        default="realistic",
        choices=["ideal", "realistic"],
        help="the world of the training pushes and the goal env (default: realistic)",
    )
    cmd.add_argument(
        "--models",
        nargs="+",
        default=list(DEFAULT_MODELS),
        help="planning models: registered predictors, or oracle (the world's own physics)",
    )
    cmd.add_argument(
        "--preset",
        default="quick",
        choices=list(PLAN_PRESETS),
        help="sizes and planner settings: tiny (a smoke test), quick (100 training pushes, "
        "10 goals, replanning every 3 steps), paper (the P1 size, 50 goals); default: quick",
    )
    cmd.add_argument(
        "--planner", default="mppi", choices=list(PLANNERS), help="the optimiser (default: mppi)"
    )
    cmd.add_argument("--episodes", type=int, help="goals per model (default: the preset's)")
    cmd.add_argument("--seed", type=int, default=0, help="seed of the training pushes and goals")
    cmd.add_argument(
        "--train-side",
        default=None,
        choices=list(PUSH_SIDES),
        help="side of the training pushes (default: the P1 pushes', forward for an L and "
        "front otherwise); any: both sides, as the goals need",
    )
    cmd.add_argument("--out", default="results", help="results folder (default: results)")
    cmd.add_argument("--workers", type=int, default=2, help="processes (collection, tuning)")
    cmd.add_argument("--no-pictures", action="store_true", help="skip the picture strip")
    cmd.add_argument(
        "--rounds",
        type=int,
        help="learning rounds: each adds the planner's own episodes to the model's training "
        "pushes and refits; every round is scored on the held-out goals (--episodes); "
        "writes loop.md, loop.csv and learning_curve.png",
    )
    cmd.add_argument(
        "--episodes-per-round",
        type=int,
        default=10,
        help="training episodes each learning round adds (default: 10)",
    )


def _plan(args: argparse.Namespace) -> None:
    from evaluation.plan_loop import run_plan_loop
    from evaluation.planning import plan_folder, run_plan

    common = {
        "preset": args.preset,
        "planner": args.planner,
        "episodes": args.episodes,
        "seed": args.seed,
        "train_side": args.train_side,
        "out": args.out,
        "workers": args.workers,
        "pictures": not args.no_pictures,
    }
    if args.rounds is None:
        run_plan(args.object, args.reality, args.models, **common)
    else:
        run_plan_loop(
            args.object,
            args.reality,
            args.models,
            rounds=args.rounds,
            episodes_per_round=args.episodes_per_round,
            **common,
        )
    root = plan_folder(args.out, args.preset, args.object, args.reality, args.seed, args.train_side)
    print((root / ("plan.md" if args.rounds is None else "loop.md")).read_text())


def _add_report(sub: argparse._SubParsersAction) -> None:

    cmd = sub.add_parser(
        "report",
        help="a preset's page from its stored results, or REPORT.md of a table.csv: ours "
        "beside the paper's, verdicts on H1-H3",
    )
    source = cmd.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--preset",
        help="write the whole page of this preset's run (table, figures, pictures, REPORT.md, "
        "timing.md, summary.md) again from its results store, as the run wrote it",
    )
    source.add_argument("--table", help="a run's table.csv")
    cmd.add_argument(
        "--out",
        help="with --preset: the results directory of the run (default: results); with "
        "--table: where REPORT.md goes (default: the table's folder)",
    )
    cmd.add_argument("--seed", type=int, default=0, help="with --preset: the run's seed")
    cmd.add_argument(
        "--title", help="the report's heading (default: the run's, else names the table)"
    )
    cmd.add_argument("--world", help="what world the rows come from (default: the run's)")
    cmd.add_argument(
        "--models",
        nargs="+",
        help="with --preset: only these predictors, as the run had them; with --table: the "
        "predictors expected in every block, in order (default: the run's)",
    )
    cmd.add_argument(
        "--z", type=float, help="standard errors a difference needs (default: the run's, else 2)"
    )
    cmd.add_argument(
        "--no-figures", action="store_true", help="skip the figures (evaluation.figures)"
    )


def _report(args: argparse.Namespace) -> None:
    """Write the figures and REPORT.md of a table, print the verdicts.

    A run's folder holds what its report was written from (``report.json``,
    ``curves.csv``): the same report is written again unless a flag says otherwise.
    """
    from evaluation.figures import write_figures
    from evaluation.report import write_report
    from evaluation.report_settings import CURVES_FILE, ReportSettings
    from evaluation.results import read_table
    from evaluation.verdicts import hypothesis_verdicts

    if args.preset is not None:
        from evaluation.presets import PRESETS, only_models, preset_named
        from evaluation.publish import publish, run_title

        label, spec = preset_named(args.preset, PRESETS)
        if args.models is not None:
            spec = only_models(spec, args.models)
        root = Path(args.out or "results") / label
        if not (root / "scores").is_dir():
            raise ValueError(f"no results store in {root}/scores: run the preset first")
        publish(root, spec, seed=args.seed, title=run_title(label, args.seed))
        print((root / "summary.md").read_text())
        print(f"page in {root}/")
        return
    table = Path(args.table)
    rows = read_table(table)
    if (table.parent / CURVES_FILE).is_file():
        rows += read_table(table.parent / CURVES_FILE)
    saved = ReportSettings.load(table.parent) or ReportSettings(title=f"Results of {table}")
    out = Path(args.out or table.parent)
    figures: list[Path] = []
    if not args.no_figures:
        drawn = list(write_figures(rows, out).values())
        # the run's order of its figures; its bars and pictures where they are
        figures = [out / name for name in saved.figures if (out / name).is_file()]
        figures += [f for f in drawn if f not in figures]
    z = saved.z if args.z is None else args.z
    path = write_report(
        rows,
        out,
        title=args.title or saved.title,
        world=args.world or saved.world,
        expected_models=args.models or saved.expected_models,
        failed=saved.failed_jobs(),
        z=z,
        figures=figures,
    )
    for v in hypothesis_verdicts(rows, z=z).values():
        print(f"{v.name}: {v.verdict}")
    print(f"report in {path}")


def _add_project(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser("project", help="time one fold per predictor; project a preset's time")
    cmd.add_argument("--preset", default="paper", help="the preset to project (default: paper)")
    cmd.add_argument("--sample", default="P1-box", help="the block timed (default: P1-box)")
    cmd.add_argument("--out", default="results", help="results directory (default: results)")
    cmd.add_argument(
        "--workers", type=int, default=2, help="processes of the projected run (default: 2)"
    )
    cmd.add_argument("--models", nargs="+", default=None, help="time only these predictors")


def _project(args: argparse.Namespace) -> None:
    from evaluation.projection import project

    project(args.preset, sample=args.sample, out=args.out, workers=args.workers, models=args.models)


_COMMANDS: dict[
    str, tuple[Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], None]]
] = {
    "run": (_add_run, _run),
    "seeds": (_add_seeds, _seeds),
    "plan": (_add_plan, _plan),
    "report": (_add_report, _report),
    "project": (_add_project, _project),
}


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m evaluation`` with every command."""
    parser = argparse.ArgumentParser(prog="python -m evaluation")
    sub = parser.add_subparsers(dest="command", required=True)
    for add, _ in _COMMANDS.values():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run the command; the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if hasattr(sys.stdout, "reconfigure"):  # a log file sees each line as it is written
        sys.stdout.reconfigure(line_buffering=True)
    try:
        _COMMANDS[args.command][1](args)
    except (ValueError, FileNotFoundError) as err:  # bad input: one line that names it
        print(f"{parser.prog} {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        if err.errno != errno.ENOSPC:
            raise
        # every write is atomic: what was stored before stays whole
        print(
            f"{parser.prog} {args.command}: error: the disk is full ({err}); the results "
            "stored before are intact: free some space and run the same command again",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        # every finished job is on disk already: say so instead of a traceback
        where = f"{args.out}/" if getattr(args, "out", None) else "the results folder"
        print(
            f"\ninterrupted: finished results are saved in {where}; run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return 130
    return 0
