"""Command line: ``python -m push_envs collect|outcomes|bench``."""

from __future__ import annotations

import argparse
import sys

from push_envs.cone import PUSH_SIDES


def main(argv: list[str] | None = None) -> int:
    """Run the ``collect``, ``outcomes`` or ``bench`` command on ``argv``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m push_envs",
        description="The push worlds: collect random cone pushes, measure what they do to "
        "the object, or time the environments.",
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
        default=None,
        choices=list(PUSH_SIDES),
        help="the side of the object the finger pushes: front (from -x), back (from +x), "
        "any, or an L's forward (may tip it) and backward (default: forward for the "
        "polyflap and the L-flap, front otherwise)",
    )
    c.add_argument(
        "--terrain", default="flat", choices=["flat", "uneven"], help="the ground (default: flat)"
    )
    c.add_argument("--orientation", default=None, help="rest orientation name, e.g. side")

    o = sub.add_parser(
        "outcomes",
        help="how often random cone pushes tip an object, per side and world",
        description="Collect pushes of one env per side and world (in memory) and print "
        "the share that tip the object beyond 30 degrees, the median slide, the deepest "
        "the finger went into the object and the share that touched it.",
    )
    o.add_argument("env_id", help="e.g. PushPolyflap-v0")
    o.add_argument("--pushes", type=int, default=200, help="pushes per side and world")
    o.add_argument("--seed", type=int, default=0, help="collection seed")
    o.add_argument("--workers", type=int, default=2, help="processes")
    o.add_argument(
        "--sides",
        nargs="+",
        choices=list(PUSH_SIDES),
        default=None,
        help="push sides (default: forward and backward for an L, front and back otherwise)",
    )
    o.add_argument(
        "--realities", nargs="+", choices=["ideal", "realistic"], default=["ideal", "realistic"]
    )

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

        kwargs = {"reality": args.reality, "terrain": args.terrain}
        if args.push_side is not None:
            kwargs["push_side"] = args.push_side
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
        context = dataset[0].context
        print(
            f"{args.out}: {len(dataset)} pushes of {dataset.obj.name} ({context.reality} world, "
            f"{context.push_side} side); {sum(c is not None for c in contacts)} touched the object"
        )
        return 0
    if args.command == "outcomes":
        from push_envs.data.outcomes import print_outcomes

        try:
            print_outcomes(
                args.env_id, args.pushes, args.seed, args.workers, args.sides, args.realities
            )
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    from push_envs.bench import bench_envs

    bench_envs(args.env_id, args.pushes, args.collect, args.workers)
    return 0


if __name__ == "__main__":
    from push_envs.processes import interrupt_on_sigterm

    interrupt_on_sigterm()  # a killed run stops as Ctrl-C stops it, its workers too
    sys.exit(main())
