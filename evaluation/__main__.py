"""Command line: ``python -m evaluation run``, ``seeds`` and ``plan``.

``run [--preset quick] [--experiments P1 P2 ...] [--models ...] [--executor ray]``: the
experiments;
``seeds [--experiment P1] [--object box] [--reality realistic] [--seeds 0 1 2]``: P1 (or
P2, P3) over collection seeds;
``plan [--object box] [--models ...] [--preset quick]``: the closed-loop planning benchmark;
``report --table results/quick/table.csv``: REPORT.md (H1-H3 verdicts) of a table;
``project [--preset paper]``: a preset's wall time, projected from one timed fold.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run; returns the exit status."""
    from evaluation import cli, planning, projection, seeds
    from evaluation.executors import EXECUTORS
    from evaluation.experiments import DEFAULT_EXPERIMENTS, EXPERIMENTS, GROUPS, PRESETS, run

    names = " ".join(GROUPS)
    choices = list(dict.fromkeys([*EXPERIMENTS, *GROUPS]))
    parser = argparse.ArgumentParser(prog="python -m evaluation")
    sub = parser.add_subparsers(dest="command", required=True)
    cmd = sub.add_parser("run", help=f"the experiments {names}: table, plots, pictures")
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
        choices=choices,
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
        help="only these of the preset's predictors (the oracle row always runs)",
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
    seeds.add_parser(sub)
    planning.add_parser(sub)
    cli.add_report_parser(sub)
    projection.add_parser(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "seeds":
            seeds.main(args)
        elif args.command == "plan":
            planning.main(args)
        elif args.command == "report":
            cli.report_main(args)
        elif args.command == "project":
            projection.main(args)
        else:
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


if __name__ == "__main__":
    sys.exit(main())
