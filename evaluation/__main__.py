"""Command line: ``python -m evaluation run [--preset quick] [--experiments P1 P2 P3]``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from evaluation.experiments import EXPERIMENTS, PRESETS, run

    parser = argparse.ArgumentParser(prog="python -m evaluation")
    sub = parser.add_subparsers(dest="command", required=True)
    cmd = sub.add_parser("run", help="the experiments P1-P3: table, plots, pictures")
    cmd.add_argument("--preset", default="quick", choices=list(PRESETS))
    cmd.add_argument(
        "--experiments", nargs="+", default=list(EXPERIMENTS), choices=list(EXPERIMENTS)
    )
    cmd.add_argument("--out", default="results", help="results directory (default: results)")
    cmd.add_argument("--seed", type=int, default=0)
    cmd.add_argument("--workers", type=int, default=2)
    cmd.add_argument("--no-pictures", action="store_true", help="skip the rendered pictures")
    args = parser.parse_args(argv)
    run(
        args.preset,
        experiments=tuple(args.experiments),
        out=args.out,
        seed=args.seed,
        workers=args.workers,
        pictures=not args.no_pictures,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
