"""Command line: ``python -m evaluation run``, ``seeds`` and ``plan``.

``run [--preset quick] [--experiments P1 P2 P3 P3B]``: the experiments;
``seeds [--experiment P1] [--object box] [--reality realistic] [--seeds 0 1 2]``: P1 (or
P2, P3) over collection seeds;
``plan [--object box] [--models ...] [--preset quick]``: the closed-loop planning benchmark;
``report --table results/quick/table.csv``: REPORT.md (H1-H3 verdicts) of a table.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run; returns the exit status."""
    from evaluation import planning, report, seeds
    from evaluation.experiments import DEFAULT_EXPERIMENTS, EXPERIMENTS, PRESETS, run

    names = " ".join(EXPERIMENTS)
    parser = argparse.ArgumentParser(prog="python -m evaluation")
    sub = parser.add_subparsers(dest="command", required=True)
    cmd = sub.add_parser("run", help=f"the experiments {names}: table, plots, pictures")
    cmd.add_argument(
        "--preset",
        default="quick",
        choices=list(PRESETS),
        help="sizes, predictors and their settings: tiny (a smoke test), quick (minutes on "
        "two cores), paper (400 training / 50 test pushes per experiment); default: quick",
    )
    cmd.add_argument(
        "--experiments",
        nargs="+",
        default=list(DEFAULT_EXPERIMENTS),
        choices=list(EXPERIMENTS),
        help=f"which experiments (default: {' '.join(DEFAULT_EXPERIMENTS)})",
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
        help="processes for collecting pushes and tuning the physics engine; the results "
        "do not depend on it (default: 2)",
    )
    cmd.add_argument("--no-pictures", action="store_true", help="skip the rendered pictures")
    seeds.add_parser(sub)
    planning.add_parser(sub)
    report.add_parser(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "seeds":
            seeds.main(args)
        elif args.command == "plan":
            planning.main(args)
        elif args.command == "report":
            report.main(args)
        else:
            run(
                args.preset,
                experiments=tuple(args.experiments),
                out=args.out,
                seed=args.seed,
                workers=args.workers,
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
