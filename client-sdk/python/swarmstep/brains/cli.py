"""The command line of the simulator brains: `python -m swarmstep.brains.<simulator> --connect
ENDPOINT --session S --robots r1,r2 --key KEY` serves the named robots of a session over the
remote-brain protocol, one brain per robot, through `swarmstep.serve`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable

from ..brain import Brain, serve
from ..errors import AttachError, ClaimRefused
from ..protocol import Setup


def parser(simulator: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=f"python -m swarmstep.brains.{simulator}",
        description=f"Serve robots of a swarmstep session with the paper's brain in {simulator}.",
    )
    ap.add_argument("--connect", required=True, help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--session", required=True, help="session id, e.g. s1")
    ap.add_argument("--robots", required=True, help="comma-separated robot ids, e.g. r1,r2")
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


def serve_main(factory: Callable[[Setup], Brain], argv: list[str] | None = None) -> None:
    """Parse the command line and serve the robots until the session ends; print how it
    ended (`swarmstep.ServeResult`)."""
    simulator = getattr(factory, "simulator", "brain")
    args = parser(simulator).parse_args(argv)
    robots = [r for r in args.robots.split(",") if r]
    if not robots:
        sys.exit("--robots: name at least one robot")
    if not args.key:
        sys.exit("--key (or SWARMSTEP_ATTACH_KEY): the session's attach key is required")
    logging.basicConfig(level=logging.INFO, format=f"{simulator}: %(message)s")
    try:
        result = serve(
            factory,
            connect=args.connect,
            session=args.session,
            robots=robots,
            key=args.key,
            take_over=args.take_over,
        )
    except (ClaimRefused, AttachError) as e:
        sys.exit(f"{simulator}: {e}")
    print(
        f"{simulator}: {result.reason} after {result.ticks} ticks "
        f"({result.frames} frames, robots {', '.join(result.robots) or 'none'})",
        flush=True,
    )
