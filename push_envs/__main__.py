"""Command line: ``python -m push_envs collect ...`` and ``python -m push_envs bench``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Run the ``collect`` or ``bench`` command on ``argv``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m push_envs",
        description="The push worlds: collect random cone pushes, or time the environments.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    c = sub.add_parser("collect", help="record random cone pushes to an HDF5 file")
    c.add_argument("env_id", help="e.g. PushBox-v0 or push_envs/PushBox-v0")
    c.add_argument("--pushes", type=int, required=True, help="how many pushes the file holds")
    c.add_argument("--out", required=True, help="HDF5 file (resumed if it exists)")
    c.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the pushes (each push's own seed derives from it)",
    )
    c.add_argument(
        "--workers", type=int, default=1, help="processes; the pushes do not depend on it"
    )
    c.add_argument(
        "--reality",
        default="ideal",
        choices=["ideal", "realistic"],
        help="ideal: the simulator is the truth; realistic: simulated real-object flaws "
        "and tracking noise (default: ideal)",
    )
    c.add_argument(
        "--push-side",
        default="front",
        choices=["front", "back", "any"],
        help="the side of the object the finger pushes (default: front)",
    )
    c.add_argument(
        "--terrain", default="flat", choices=["flat", "uneven"], help="the ground (default: flat)"
    )
    c.add_argument("--orientation", default=None, help="rest orientation name, e.g. side")

    b = sub.add_parser("bench", help="env steps/s against raw PyBullet, and collection time")
    b.add_argument("--env-id", default="push_envs/PushBox-v0")
    b.add_argument("--pushes", type=int, default=40, help="pushes timed for the step rates")
    b.add_argument(
        "--collect", type=int, default=1000, help="pushes collected for the wall time (0: skip)"
    )
    b.add_argument("--workers", type=int, default=2)

    args = parser.parse_args(argv)
    if args.command == "collect":
        from push_envs.data import collect

        kwargs = {"reality": args.reality, "push_side": args.push_side, "terrain": args.terrain}
        if args.orientation is not None:
            kwargs["orientation"] = args.orientation
        try:
            dataset = collect(
                args.env_id, args.pushes, args.seed, path=args.out, workers=args.workers, **kwargs
            )
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        contacts = [ep.first_contact for ep in dataset]
        print(
            f"{args.out}: {len(dataset)} pushes of {dataset.obj.name} ({args.reality} world, "
            f"{args.push_side} side); {sum(c is not None for c in contacts)} touched the object"
        )
        return 0
    from push_envs.bench import bench_envs

    bench_envs(args.env_id, args.pushes, args.collect, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
