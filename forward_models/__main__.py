"""Command line: ``python -m forward_models bench [features|lwpr|kdef|pybullet|models]``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m forward_models")
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="speed figures of the forward models")
    bench.add_argument(
        "what",
        nargs="?",
        default="all",
        choices=["all", "features", "lwpr", "kdef", "pybullet", "models"],
    )
    bench.add_argument(
        "--pushes", type=int, default=None, help="pushes (features: 700; models: 400)"
    )
    bench.add_argument(
        "--models", nargs="+", default=None, help="predictors of 'models' (default: a few)"
    )
    args = parser.parse_args(argv)

    if args.what in ("all", "features"):
        from forward_models.bench import bench_features

        bench_features(n_pushes=args.pushes or 700)
    if args.what in ("all", "lwpr"):
        from forward_models.lwpr.bench import bench_lwpr, bench_push_fits

        bench_lwpr()
        bench_push_fits()
    if args.what in ("all", "kdef"):
        from forward_models.kde.bench import bench_kdef

        bench_kdef()
    if args.what in ("all", "pybullet"):
        from forward_models.bench import bench_pybullet

        bench_pybullet()
    if args.what in ("all", "models"):
        from forward_models.bench_models import DEFAULT_BENCH_MODELS, bench_models

        bench_models(args.models or DEFAULT_BENCH_MODELS, n_pushes=args.pushes or 400)
    return 0


if __name__ == "__main__":
    from push_envs.processes import interrupt_on_sigterm

    interrupt_on_sigterm()  # a killed run stops as Ctrl-C stops it, its workers too
    sys.exit(main())
