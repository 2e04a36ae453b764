"""The command line of the simulator brains: `python -m swarmstep.brains.<simulator> --connect
ENDPOINT --session S --robots r1,r2 --key KEY` serves the named robots of a session over the
remote-brain protocol, one brain per robot, through `swarmstep.serve`."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any


def parser(simulator: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=f"python -m swarmstep.brains.{simulator}",
        description=f"Serve robots of a swarmstep session with the paper's brain in {simulator}.",
    )
    ap.add_argument(
        "--connect", required=True, help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447"
    )
    ap.add_argument("--session", required=True, help="session id, e.g. s1")
    ap.add_argument(
        "--robots", required=True, help="comma-separated robot ids, e.g. r1,r2"
    )
    ap.add_argument(
        "--key",
        default=os.environ.get("SWARMSTEP_ATTACH_KEY"),
        help="the session's attach key (default: $SWARMSTEP_ATTACH_KEY)",
    )
    ap.add_argument(
        "--take-over",
        action="store_true",
        help="take the robots over from a brain that holds them",
    )
    return ap


def serve_main(
    factory: Callable[[dict[str, Any]], Any], argv: list[str] | None = None
) -> None:
    simulator = getattr(factory, "simulator", "brain")
    args = parser(simulator).parse_args(argv)
    robots = [r for r in args.robots.split(",") if r]
    if not robots:
        sys.exit("--robots: name at least one robot")
    if not args.key:
        sys.exit(
            "--key (or SWARMSTEP_ATTACH_KEY): the session's attach key is required"
        )
    # The package's protocol layer; imported here so the brains work without it (tests, replay).
    try:
        from swarmstep import serve  # type: ignore[attr-defined]
    except ImportError as e:
        sys.exit(f"swarmstep.serve (the remote-brain protocol) is not available here: {e}")

    serve(
        factory,
        connect=args.connect,
        session=args.session,
        robots=robots,
        key=args.key,
        take_over=args.take_over,
    )
