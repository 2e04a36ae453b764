#!/usr/bin/env python3
"""A Braitenberg vehicle as a swarmstep remote brain, written from docs/PROTOCOL.md alone.

It drives towards whatever active target it sees (crossed excitatory wiring from the camera
sectors to the wheels: Braitenberg's vehicle 2b, "aggression") and away from obstacles (the
distance sensors slow the wheel on the far side, so the robot turns away from the near side).
It has no neurons and learns nothing: signals are accepted and ignored.

    pip install eclipse-zenoh==1.10.2
    swarmstep serve --zenoh tcp/127.0.0.1:7447 &
    curl -s localhost:8080/v1/sessions -H 'content-type: application/json' \\
      -d '{"preset":"paper-sim1","brains":{"r1":"remote"}}'
    python3 braitenberg.py --connect tcp/127.0.0.1:7447 --session s1 --robot r1

It runs until the session goes away, `--ticks N` frames have been answered, or Ctrl-C.
"""

import argparse
import hashlib
import json
import sys
import threading
import time

try:
    import zenoh
except ImportError:
    sys.exit("braitenberg.py needs the Zenoh binding: pip install eclipse-zenoh")

PROTOCOL_VERSION = 1


def client_config(endpoints):
    """A client-mode session to the server's endpoints, multicast scouting off."""
    return zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": endpoints},
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )


def open_with_retry(endpoints, retry, give_up):
    """A client fails at once if nothing listens yet: retry until `give_up` (seconds)."""
    start = time.monotonic()
    while True:
        try:
            return zenoh.open(client_config(endpoints))
        except zenoh.ZError as e:
            if time.monotonic() - start > give_up:
                sys.exit(f"cannot connect to {endpoints}: {e}")
            time.sleep(retry)


def fetch_setup(z, session, robot, retry, give_up):
    """Get `swarmstep/<s>/<r>/setup` until the session answers; refuse another version."""
    key = f"swarmstep/{session}/{robot}/setup"
    start = time.monotonic()
    while True:
        for reply in z.get(key, timeout=2.0):
            if reply.ok is None:
                message = reply.err.payload.to_string()
                sys.exit(f"the server refused robot {robot}: {message}")
            setup = json.loads(reply.ok.payload.to_string())
            if setup.get("protocol_version") != PROTOCOL_VERSION:
                sys.exit(
                    f"the server speaks protocol version {setup.get('protocol_version')}, "
                    f"this brain {PROTOCOL_VERSION}"
                )
            return setup
        if time.monotonic() - start > give_up:
            sys.exit(f"no session {session} answers {key}")
        time.sleep(retry)


class Braitenberg:
    """Camera sectors cross-wired to the wheels, distance sensors uncrossed and inhibitory."""

    def __init__(self, robot, base, top, gain=2.0, avoid=1.5):
        self.robot = robot
        self.base = base
        self.top = top
        self.gain = gain
        self.avoid = avoid
        self.last = None  # the last command sent (a resent frame gets it again)
        self.lock = threading.Lock()

    def wheels(self, frame):
        # How much of any colour fills the left / right camera sector (centre counts for both).
        left_eye = right_eye = 0.0
        for c in frame["colours"]:
            v_left, v_centre, v_right = c["vision"]
            left_eye = max(left_eye, v_left + 0.5 * v_centre)
            right_eye = max(right_eye, v_right + 0.5 * v_centre)
        near_left, near_right = frame["distance"]
        touch_left, touch_right = frame["contact"]
        # Crossed excitation: the left eye drives the right wheel, so the robot turns to light.
        left = self.base * (1.0 + self.gain * right_eye) - self.avoid * self.base * near_right
        right = self.base * (1.0 + self.gain * left_eye) - self.avoid * self.base * near_left
        if touch_left or touch_right:  # bumped: back off, turning away from the bumped side
            left, right = (-self.base, 0.0) if touch_right else (0.0, -self.base)
        clamp = lambda x: max(-self.top, min(self.top, x))  # noqa: E731
        return clamp(left), clamp(right)

    def answer(self, frame):
        """The command for `frame`, or raise ValueError with why it cannot be answered."""
        if frame.get("protocol_version") != PROTOCOL_VERSION:
            raise ValueError(
                f"frame has protocol version {frame.get('protocol_version')}, "
                f"this brain speaks {PROTOCOL_VERSION}"
            )
        if frame.get("robot") != self.robot:
            raise ValueError(f"frame is for robot {frame.get('robot')!r}, this brain serves {self.robot!r}")
        with self.lock:
            if self.last is not None:
                if frame["tick"] == self.last["tick"]:
                    return self.last
                if frame["tick"] < self.last["tick"]:
                    raise ValueError(
                        f"frame tick {frame['tick']} is before the last processed tick {self.last['tick']}"
                    )
            left, right = self.wheels(frame)
            self.last = {
                "protocol_version": PROTOCOL_VERSION,
                "tick": frame["tick"],
                "robot": self.robot,
                "left": left,
                "right": right,
            }
            return self.last

    def digest(self):
        """SHA-256 over what determines this brain's future: its parameters and last command."""
        with self.lock:
            state = [self.robot, self.base, self.top, self.gain, self.avoid, self.last]
        return hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", action="append", required=True, help="Zenoh endpoint of the server")
    p.add_argument("--session", required=True)
    p.add_argument("--robot", required=True)
    p.add_argument("--ticks", type=int, default=0, help="detach after answering this many frames")
    p.add_argument("--give-up", type=float, default=60.0, help="seconds to keep retrying to attach")
    args = p.parse_args()

    z = open_with_retry(args.connect, 0.2, args.give_up)
    setup = fetch_setup(z, args.session, args.robot, 0.2, args.give_up)
    params = setup.get("brain", {})
    brain = Braitenberg(
        args.robot,
        base=float(params.get("wheel_base_speed", 0.1)),
        top=float(params.get("wheel_max_speed", 0.3)),
    )
    done = threading.Event()
    answered = [0]
    prefix = f"swarmstep/{args.session}/{args.robot}"

    def on_tick(query):
        try:
            frame = json.loads(query.payload.to_string())
            command = brain.answer(frame)
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            query.reply_err(f"cannot answer this frame: {e}")
            return
        query.reply(query.key_expr, json.dumps(command))
        answered[0] += 1
        if args.ticks and answered[0] >= args.ticks:
            done.set()

    def on_state(query):
        what = dict(kv.split("=", 1) for kv in str(query.parameters).replace("&", ";").split(";") if "=" in kv)
        if what.get("what", "digest") == "digest":
            tick = brain.last["tick"] if brain.last else None
            reply = {"protocol_version": PROTOCOL_VERSION, "robot": args.robot, "tick": tick, "digest": brain.digest()}
            query.reply(query.key_expr, json.dumps(reply))
        else:
            query.reply_err("a Braitenberg vehicle has no neurons or synapses to show")

    def on_session(sample):
        if sample.kind == zenoh.SampleKind.DELETE:
            done.set()

    # Queryables first, then the liveliness token: once the server sees it, frames come.
    ticks = z.declare_queryable(f"{prefix}/tick", on_tick)
    state = z.declare_queryable(f"{prefix}/state", on_state)
    ended = z.liveliness().declare_subscriber(f"swarmstep/{args.session}/session", on_session)
    token = z.liveliness().declare_token(f"{prefix}/alive")
    print(f"braitenberg brain of {args.robot} attached to {args.session} at tick {setup['tick']}", flush=True)
    try:
        while not done.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    token.undeclare()
    for d in (ended, state, ticks):
        d.undeclare()
    z.close()
    print(f"braitenberg brain of {args.robot} detached after {answered[0]} frames", flush=True)


if __name__ == "__main__":
    main()
