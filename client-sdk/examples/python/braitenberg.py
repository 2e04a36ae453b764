#!/usr/bin/env python3
"""A Braitenberg vehicle as a swarmstep remote brain, written from docs/PROTOCOL.md alone.

It drives towards whatever active target it sees (crossed excitatory wiring from the camera
sectors to the wheels: Braitenberg's vehicle 2b, "aggression") and away from obstacles (the
distance sensors slow the wheel on the far side, so the robot turns away from the near side).
It has no neurons and learns nothing: signals are accepted and ignored.

    pip install eclipse-zenoh==1.10.2
    swarmstep serve --zenoh tcp/127.0.0.1:7447 &
    key=$(curl -s localhost:8080/v1/sessions -H 'content-type: application/json' \\
      -d '{"preset":"paper-sim1","brains":{"r1":"remote"}}' | jq -r .attach_key)
    python3 braitenberg.py --connect tcp/127.0.0.1:7447 --session s1 --robot r1 --key "$key"

It runs until the session goes away (its token missing for 3 s while connected: a router
restart in between does not end it), `--ticks N` frames have been answered, or Ctrl-C.
"""

import argparse
import hashlib
import hmac
import json
import os
import sys
import threading
import time

try:
    import zenoh
except ImportError:
    sys.exit("braitenberg.py needs the Zenoh binding: pip install eclipse-zenoh")

PROTOCOL_VERSION = 2
# How long the session's liveliness token may be missing, while connected, before the brain
# takes the session for ended (a router restart takes about a second): `--session-grace`.
SESSION_GONE_GRACE = 3.0


class Signer:
    """Signatures under the session's attach key: HMAC-SHA256 over "<kind> <session>/<robot>\\n"
    followed by the message's body, in hex, carried as the Zenoh attachment."""

    def __init__(self, key, session, robot):
        self.key = key.encode()
        self.prefix = f"{session}/{robot}\n".encode()

    def sign(self, kind, body):
        if isinstance(body, str):
            body = body.encode()
        return hmac.new(self.key, kind.encode() + b" " + self.prefix + body, hashlib.sha256).hexdigest()

    def valid(self, kind, body, attachment):
        """Whether `attachment` (a ZBytes or None) is the signature of `body`."""
        if attachment is None:
            return False
        return hmac.compare_digest(self.sign(kind, body).encode(), attachment.to_bytes().strip().lower())


def client_config(endpoints):
    """A client-mode session to the server's endpoints, multicast scouting off."""
    return zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "client",
                # A dropped connection (the server or a router in between restarted) is retried
                # by zenoh itself, as swarmstep-brain does.
                "connect": {
                    "endpoints": endpoints,
                    "retry": {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2.0},
                },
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


def fetch_setup(z, signer, session, robot, retry, give_up):
    """Get `swarmstep/<s>/<r>/setup` (signed) until the session answers; only a signed reply
    counts; refuse another version."""
    key = f"swarmstep/{session}/{robot}/setup"
    request = json.dumps({"protocol_version": PROTOCOL_VERSION, "session": session, "robot": robot})
    start = time.monotonic()
    while True:
        refused = None
        replies = z.get(
            key,
            payload=request,
            attachment=signer.sign("setup", request),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=2.0,
        )
        for reply in replies:
            if reply.ok is None:
                refused = reply.err.payload.to_string()
                continue
            body = reply.ok.payload.to_bytes()
            if not signer.valid("setup-reply", body, reply.ok.attachment):
                continue  # not the server's
            setup = json.loads(body)
            if setup.get("protocol_version") != PROTOCOL_VERSION:
                sys.exit(
                    f"the server speaks protocol version {setup.get('protocol_version')}, "
                    f"this brain {PROTOCOL_VERSION}"
                )
            return setup
        if refused is not None:
            # "wrong attach key for session …", or the robot is not remote there.
            sys.exit(refused if refused.startswith("wrong attach key") else f"the server refused robot {robot}: {refused}")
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
    p.add_argument(
        "--key",
        default=os.environ.get("SWARMSTEP_ATTACH_KEY"),
        help="the session's attach key (attach_key from POST /v1/sessions); default $SWARMSTEP_ATTACH_KEY",
    )
    p.add_argument("--ticks", type=int, default=0, help="detach after answering this many frames")
    p.add_argument("--give-up", type=float, default=60.0, help="seconds to keep retrying to attach")
    p.add_argument(
        "--session-grace",
        type=float,
        default=SESSION_GONE_GRACE,
        help="seconds the session may be gone, while connected, before the brain ends (e.g. a server restarting on its data dir)",
    )
    args = p.parse_args()
    if not args.key:
        sys.exit("give the session's attach key with --key KEY or SWARMSTEP_ATTACH_KEY")
    signer = Signer(args.key, args.session, args.robot)

    z = open_with_retry(args.connect, 0.2, args.give_up)
    setup = fetch_setup(z, signer, args.session, args.robot, 0.2, args.give_up)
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
        body = query.payload.to_bytes() if query.payload is not None else b""
        if not signer.valid("frame", body, query.attachment):
            query.reply_err("refused: the frame is not signed with this brain's attach key")
            return
        try:
            command = brain.answer(json.loads(body))
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            query.reply_err(f"cannot answer this frame: {e}")
            return
        text = json.dumps(command)
        query.reply(query.key_expr, text, attachment=signer.sign("command", text))
        answered[0] += 1
        if args.ticks and answered[0] >= args.ticks:
            done.set()

    def on_state(query):
        parameters = str(query.parameters)
        if not signer.valid("state", parameters, query.attachment):
            query.reply_err("refused: the state query is not signed with this brain's attach key")
            return
        what = dict(kv.split("=", 1) for kv in parameters.replace("&", ";").split(";") if "=" in kv)
        if what.get("what", "digest") == "digest":
            tick = brain.last["tick"] if brain.last else None
            reply = {"protocol_version": PROTOCOL_VERSION, "robot": args.robot, "tick": tick, "digest": brain.digest()}
            text = json.dumps(reply)
            query.reply(query.key_expr, text, attachment=signer.sign("state-reply", text))
        else:
            query.reply_err("a Braitenberg vehicle has no neurons or synapses to show")

    def on_attach(query):
        """The server's attach check: answer its challenge, signed, to count as attached."""
        body = query.payload.to_bytes() if query.payload is not None else b""
        if not signer.valid("attach", body, query.attachment):
            query.reply_err("refused: the attach check is not signed with this brain's attach key")
            return
        check = json.loads(body)
        if check.get("session") != args.session or check.get("robot") != args.robot:
            query.reply_err(f"this brain serves {args.session}/{args.robot}")
            return
        answer = {
            "protocol_version": PROTOCOL_VERSION,
            "session": args.session,
            "robot": args.robot,
            "answer": check["challenge"],
        }
        text = json.dumps(answer)
        query.reply(query.key_expr, text, attachment=signer.sign("attach-reply", text))

    # The session's token went away: the session ended, or only the connection to it dropped (a
    # router in between restarted). The loop below tells which, as swarmstep-brain does: the
    # brain ends once the token has been missing for --session-grace seconds while connected.
    gone = threading.Event()

    def on_session(sample):
        if sample.kind == zenoh.SampleKind.DELETE:
            gone.set()
        else:
            gone.clear()

    def connected():
        return bool(list(z.info.routers_zid()) or list(z.info.peers_zid()))

    def session_alive():
        replies = z.liveliness().get(f"swarmstep/{args.session}/session", timeout=1.0)
        return any(reply.ok is not None for reply in replies)

    # Queryables first, then the liveliness token: once the server sees it, it checks the key,
    # then frames come.
    checks = z.declare_queryable(f"{prefix}/attach", on_attach)
    ticks = z.declare_queryable(f"{prefix}/tick", on_tick)
    state = z.declare_queryable(f"{prefix}/state", on_state)
    ended = z.liveliness().declare_subscriber(f"swarmstep/{args.session}/session", on_session)
    token = z.liveliness().declare_token(f"{prefix}/alive")
    print(f"braitenberg brain of {args.robot} attached to {args.session} at tick {setup['tick']}", flush=True)
    missing_since = None
    try:
        while not done.wait(0.25):
            if not gone.is_set():
                missing_since = None
            elif not connected():
                missing_since = None
            elif session_alive():
                gone.clear()
                missing_since = None
            elif missing_since is None:
                missing_since = time.monotonic()
            elif time.monotonic() - missing_since >= args.session_grace:
                print(f"session {args.session} ended", flush=True)
                break
    except KeyboardInterrupt:
        pass
    token.undeclare()
    for d in (ended, state, ticks, checks):
        d.undeclare()
    z.close()
    print(f"braitenberg brain of {args.robot} detached after {answered[0]} frames", flush=True)


if __name__ == "__main__":
    main()
