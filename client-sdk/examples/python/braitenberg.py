#!/usr/bin/env python3
"""A Braitenberg vehicle as a swarmstep remote brain, on swarmstep.Brain and swarmstep.serve.

It drives towards the active target it sees (the camera sectors cross-wired to the wheels:
Braitenberg's vehicle 2b, "aggression") and away from obstacles (a near distance sensor slows
the far wheel); bumped, it backs off. It has no neurons and learns nothing.

    pip install ./client-sdk/python
    python3 braitenberg.py --connect tcp/127.0.0.1:7447 --session s1 --robot r1 --key "$key"

It runs until the session ends (its token missing for --session-grace seconds while connected),
its robots are taken over, --ticks ticks have been answered, or Ctrl-C.
"""

import argparse
import hashlib
import logging
import os
import sys

import swarmstep


class Braitenberg(swarmstep.Brain):
    def __init__(self, setup: swarmstep.Setup, gain: float = 2.0, avoid: float = 1.5) -> None:
        self.top = float(setup.brain.get("wheel_max_speed", 0.3))
        self.base, self.gain, self.avoid = self.top / 3, gain, avoid
        self.last = (0.0, 0.0)

    def step(self, frame: swarmstep.Frame) -> tuple[float, float]:
        # How much of any colour fills the left / right camera sector (the centre counts for both).
        left_eye = max((c.vision[0] + 0.5 * c.vision[1] for c in frame.colours), default=0.0)
        right_eye = max((c.vision[2] + 0.5 * c.vision[1] for c in frame.colours), default=0.0)
        near_left, near_right = frame.distance
        left = self.base * (1 + self.gain * right_eye - self.avoid * near_right)
        right = self.base * (1 + self.gain * left_eye - self.avoid * near_left)
        if frame.contact[1]:  # bumped on the right: back off turning left
            left, right = -self.base, 0.0
        elif frame.contact[0]:
            left, right = 0.0, -self.base
        self.last = (max(-self.top, min(self.top, left)), max(-self.top, min(self.top, right)))
        return self.last

    def digest(self) -> str:
        # Its future depends on its parameters alone (the last command is only kept for show).
        return hashlib.sha256(repr((self.top, self.gain, self.avoid)).encode()).hexdigest()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", action="append", required=True, help="Zenoh endpoint of the server")
    p.add_argument("--session", required=True)
    p.add_argument(
        "--robot", "--robots", dest="robots", help="robots to serve, e.g. r1,r2 (default: all)"
    )
    p.add_argument(
        "--key", default=os.environ.get("SWARMSTEP_ATTACH_KEY"), help="the session's attach_key"
    )
    p.add_argument("--take-over", action="store_true", help="replace the robots' current brains")
    p.add_argument("--ticks", type=int, help="stop after answering this many ticks")
    p.add_argument("--give-up", type=float, default=60.0, help="seconds to keep retrying to attach")
    p.add_argument(
        "--session-grace", type=float, default=3.0, help="seconds the session may be gone"
    )
    args = p.parse_args()
    if not args.key:
        sys.exit("give the session's attach key with --key KEY or SWARMSTEP_ATTACH_KEY")
    logging.basicConfig(level=logging.INFO, format="braitenberg: %(message)s", stream=sys.stdout)
    try:
        result = swarmstep.serve(
            Braitenberg,
            connect=args.connect,
            session=args.session,
            robots=args.robots.split(",") if args.robots else None,
            key=args.key,
            take_over=args.take_over,
            ticks=args.ticks,
            give_up=args.give_up,
            session_grace=args.session_grace,
        )
    except swarmstep.AttachError as e:
        sys.exit(f"braitenberg: {e}")
    except KeyboardInterrupt:
        return
    print(f"braitenberg: detached after {result.frames} frames ({result.reason})", flush=True)


if __name__ == "__main__":
    main()
