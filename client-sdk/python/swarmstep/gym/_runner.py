"""A session whose remote robots are driven from Python, one tick per call, for the environments.

The :class:`Runner` owns the server (one it started, or one it was given), the session, and a
:class:`Lockstep` — one remote brain holding the driven robots. The session free-runs
(``POST …/run``) under the ``wait`` deadline policy, so each tick waits for the environment's
actions: ``step(actions)`` answers the open tick's frames and returns the next tick's.
Invariant: each tick is answered once, with the actions given for it; a frame the server asks
again is answered with the same command; the frames returned are the server's bits.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from .. import protocol as p
from ..client import Client
from ..errors import ApiError, SwarmstepError, UsageError
from ..local import LocalServer
from ..protocol import Frame
from ..remote import LeaseRequest, Link, StateRequest, TickRequest, default_connect, finalise

log = logging.getLogger("swarmstep.gym")

# A run condition no episode reaches (the API's bound on `ticks`): episodes end in the env.
FOREVER = {"ticks": 1_000_000_000}


class EnvError(SwarmstepError):
    """The environment's session cannot go on (it failed, was deleted, or stopped)."""


class Lockstep:
    """One remote brain that holds the driven robots and hands their frames to Python."""

    def __init__(
        self, client: Client, connect: str | Sequence[str], session: str, key: str
    ) -> None:
        self.client = client
        self.session = session
        self.link = Link(connect, session, key, lease_handler=self._on_lease)
        self._lock = threading.Lock()
        self._leased = threading.Condition(self._lock)
        self.epochs: dict[str, int] = {}
        self._lease_count = 0
        self.pending: TickRequest | None = None
        # The tick last answered and its commands, for a tick query the server sends again.
        self._answered: tuple[int, list[dict[str, Any]]] | None = None

    def attach(self, robots: Sequence[str], timeout: float = 30.0) -> None:
        """Claim ``robots``, declare the brain, and wait until its lease query is answered."""
        self.link.open()
        self.link.claim(list(robots), take_over=False)
        self.link.start()
        self.wait_lease(0, timeout)

    def wait_lease(self, after: int, timeout: float) -> None:
        """Wait until more than ``after`` lease queries have been answered."""
        deadline = time.monotonic() + timeout
        with self._leased:
            while self._lease_count <= after:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise EnvError(f"session {self.session}: no lease query came in {timeout} s")
                self._leased.wait(left)

    @property
    def lease_count(self) -> int:
        with self._lock:
            return self._lease_count

    def _on_lease(self, request: LeaseRequest) -> None:
        # Answered in Zenoh's callback: the env may be blocked in an HTTP call (a reset) that
        # waits for this answer.
        with self._leased:
            self.epochs = {entry.robot: entry.epoch for entry in request.lease.leases}
            if request.lease.reason == "reset" or any(e.setup for e in request.lease.leases):
                self._answered = None
            self.link.answer_lease(request, sorted(self.epochs))
            self._lease_count += 1
            self._leased.notify_all()

    def frames(self, tick: int, timeout: float) -> dict[str, Frame]:
        """The frames of ``tick`` (every driven robot), waiting up to ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        next_check = time.monotonic() + 1.0
        while True:
            if self.pending is not None and self.pending.tick.tick == tick:
                # A newer query of the same tick (the server asked again) replaces it.
                self._drain_same_tick(tick)
                return self._frames_of(self.pending)
            request = self.link.next(0.05)
            if request is not None:
                self._take(request, tick)
                continue
            now = time.monotonic()
            if now >= next_check:
                next_check = now + 1.0
                self._check_session(tick)
            if now >= deadline:
                raise EnvError(
                    f"session {self.session}: no frames for tick {tick} in {timeout} s "
                    f"({self.client.session(self.session).reason})"
                )

    def _drain_same_tick(self, tick: int) -> None:
        while True:
            try:
                request = self.link.requests.get_nowait()
            except queue.Empty:
                return
            self._take(request, tick)

    def _take(self, request: Any, tick: int) -> None:
        if isinstance(request, TickRequest):
            asked = request.tick.tick
            answered = self._answered
            with self._lock:
                epochs = dict(self.epochs)
            if any(
                isinstance(f, p.Frame) and epochs.get(f.robot) != f.epoch
                for f in request.tick.frames
            ):
                # Asked before a reset or a take-over: no longer this brain's to answer.
                finalise(request.query)
            elif answered is not None and asked == answered[0]:
                self.link.answer_tick(request, answered[1], [])  # our answer was lost
            elif asked == tick:
                if self.pending is not None:
                    finalise(self.pending.query)
                self.pending = request
            else:
                log.debug("tick query of tick %d while at tick %d: dropped", asked, tick)
                finalise(request.query)
        elif isinstance(request, StateRequest):
            self._on_state(request)
        elif isinstance(request, LeaseRequest):  # pragma: no cover - answered in the callback
            self._on_lease(request)

    def _on_state(self, request: StateRequest) -> None:
        s, b = self.link.session, self.link.brain
        why = "this robot is driven by a Python environment: it keeps no brain state"
        if request.state.what == "snapshot":
            robot = request.state.robot or ""
            body = p.snapshot_reply(s, b, robot, self.epochs.get(robot, 0), None, why)
        else:
            refused = [
                {"robot": r, "epoch": e, "message": why} for r, e in sorted(self.epochs.items())
            ]
            body = p.digests_reply(s, b, [], refused)
        self.link.answer_state(request, body)

    def _frames_of(self, request: TickRequest) -> dict[str, Frame]:
        out: dict[str, Frame] = {}
        for f in request.tick.frames:
            if isinstance(f, p.BadFrame):
                raise EnvError(
                    f"session {self.session}: a frame this package cannot read: {f.message}"
                )
            out[f.robot] = f
        return out

    def answer(self, wheels: Mapping[str, tuple[float, float]]) -> None:
        """Answer the pending tick with these wheel speeds (one pair per robot of its frames)."""
        request = self.pending
        if request is None:
            raise EnvError("no tick is waiting for actions (reset the environment first)")
        tick = request.tick.tick
        self._drain_same_tick(tick)
        request = self.pending
        assert request is not None
        commands: list[dict[str, Any]] = []
        refused: list[dict[str, Any]] = []
        with self._lock:
            epochs = dict(self.epochs)
        for f in request.tick.frames:
            if isinstance(f, p.BadFrame):
                if f.robot is not None and f.epoch is not None:
                    refused.append(p.refusal(f.robot, f.epoch, tick, f.message))
            elif epochs.get(f.robot) != f.epoch:
                refused.append(
                    p.refusal(f.robot, f.epoch, tick, f"epoch {f.epoch} is not this brain's lease")
                )
            else:
                left, right = wheels[f.robot]
                commands.append(p.command(tick, f.robot, f.epoch, left, right, None))
        self.pending = None
        self._answered = (tick, commands)
        self.link.answer_tick(request, commands, refused)

    def answer_open(self, stopped: bool) -> None:
        """Answer the open tick, and any tick asked meanwhile, with both wheels stopped."""
        while True:
            try:
                request = self.link.requests.get_nowait()
            except queue.Empty:
                break
            if isinstance(request, TickRequest):
                if self.pending is not None:
                    finalise(self.pending.query)
                self.pending = request
            elif isinstance(request, StateRequest):
                self._on_state(request)
        if self.pending is not None and stopped:
            wheels = {
                f.robot: (0.0, 0.0) for f in self.pending.tick.frames if isinstance(f, p.Frame)
            }
            self.answer(wheels)

    def forget(self) -> None:
        """Drop the open tick and every tick query still queued (before a reset)."""
        if self.pending is not None:
            finalise(self.pending.query)
            self.pending = None
        self._answered = None
        while True:
            try:
                request = self.link.requests.get_nowait()
            except queue.Empty:
                return
            if isinstance(request, StateRequest):
                self._on_state(request)
            else:
                finalise(request.query)

    def _check_session(self, tick: int) -> None:
        with self._lock:
            if self._lease_count and not self.epochs:
                raise EnvError(
                    f"session {self.session}: the robots were taken over by another brain"
                )
        try:
            s = self.client.session(self.session)
        except ApiError as e:
            raise EnvError(f"session {self.session}: {e}") from e
        if s.status == "failed":
            raise EnvError(f"session {self.session} failed: {s.error or s.reason}")
        if s.status in ("paused", "finished"):
            raise EnvError(
                f"session {self.session} is {s.status} at tick {s.tick} ({s.reason}); "
                f"the environment waits for tick {tick}"
            )

    def close(self) -> None:
        self.forget()
        self.link.close()


class Runner:
    """The server, the session and the lockstep brain behind an environment.

    ``driven`` robots are remote and driven from Python (``None``: every robot); the others
    keep the session's own brains. ``server`` is the URL of a running ``swarmstep serve``
    (``connect`` its Zenoh endpoint); without it, ``swarmstep serve`` is started from
    ``binary`` (default: ``$SWARMSTEP_BIN`` or the one on PATH) on free loopback ports.
    """

    def __init__(
        self,
        *,
        preset: str | None,
        config: Mapping[str, Any] | None,
        driven: Sequence[str] | None,
        seed: int | None,
        server: str | None,
        binary: str | None,
        connect: str | Sequence[str] | None,
        token: str | None,
        timeout_ms: int,
        frame_timeout: float,
    ) -> None:
        if (preset is None) == (config is None):
            raise UsageError("give exactly one of preset= and config=")
        self._local: LocalServer | None = None
        if server is None:
            self._local = LocalServer(binary).start()
            server = self._local.url
            connect = self._local.zenoh
        self.client = Client(server, token)
        self.connect: str | Sequence[str] = connect or default_connect()
        self.preset = preset
        self.config: dict[str, Any] = (
            dict(config) if config is not None else self.client.preset(preset or "")
        )
        self.robots: list[str] = [str(r["id"]) for r in self.config["robots"]]
        self.colours: list[str] = [str(c) for c in self.config["chain"]]
        self.max_speed = float(self.config["body"]["max_speed"])
        self.driven = list(driven) if driven is not None else list(self.robots)
        unknown = [r for r in self.driven if r not in self.robots]
        if unknown:
            raise UsageError(
                f"no robot {', '.join(unknown)} in this scenario (robots: {', '.join(self.robots)})"
            )
        self.seed = seed
        self.timeout_ms = timeout_ms
        self.frame_timeout = frame_timeout
        self.session_id: str | None = None
        self.lockstep: Lockstep | None = None
        self.tick = 0

    def drive_only(self, robot: str) -> None:
        """Drive ``robot`` alone (before the first reset); the others keep their own brains."""
        if robot not in self.robots:
            raise UsageError(
                f"no robot {robot} in this scenario (robots: {', '.join(self.robots)})"
            )
        self.driven = [robot]

    def _create(self, seed: int | None) -> None:
        s = self.client.create_session(
            self.preset,
            config=None if self.preset else self.config,
            seed=seed,
            brains=dict.fromkeys(self.driven, "remote"),
            remote={"deadline": "wait", "timeout_ms": self.timeout_ms},
        )
        self.session_id = s.id
        self.seed = s.seed
        self.lockstep = Lockstep(self.client, self.connect, s.id, s.attach_key)
        self.lockstep.attach(self.driven)

    def _drop_session(self) -> None:
        if self.lockstep is not None:
            self.lockstep.close()
            self.lockstep = None
        if self.session_id is not None:
            try:
                self.client.delete_session(self.session_id)
            except SwarmstepError as e:
                log.debug("delete %s: %s", self.session_id, e)
            self.session_id = None

    def reset(self, seed: int | None) -> dict[str, Frame]:
        """Back to tick 0 (under ``seed``, or the session's seed); the frames of tick 0."""
        if self.session_id is None or self.lockstep is None:
            self._create(seed if seed is not None else self.seed)
        else:
            self._reset_session(seed)
        assert self.session_id is not None and self.lockstep is not None
        self.client.run(self.session_id, FOREVER)
        self.tick = 0
        return self.lockstep.frames(0, self.frame_timeout)

    def _reset_session(self, seed: int | None) -> None:
        assert self.session_id is not None and self.lockstep is not None
        lockstep = self.lockstep
        # A pause is read between two ticks: while the session waits for this brain's answer to
        # an open tick, it lands only once that tick is answered. So pause from another thread
        # and answer the open ticks (wheels stopped: the episode is being thrown away) meanwhile.
        failure: list[BaseException] = []
        session_id = self.session_id

        def pause() -> None:
            try:
                self.client.pause(session_id)
            except ApiError as e:
                if e.code != "wrong_state":
                    failure.append(e)

        pausing = threading.Thread(target=pause, daemon=True)
        pausing.start()
        while pausing.is_alive():
            lockstep.answer_open(stopped=True)
            pausing.join(0.01)
        if failure:
            raise failure[0]
        lockstep.forget()
        leases = lockstep.lease_count
        try:
            s = self.client.reset(self.session_id, seed=seed if seed != self.seed else None)
        except ApiError as e:
            if seed is None or e.status >= 500:
                raise
            # A server whose reset takes no seed: a new session under that seed instead.
            log.info("reset with a seed refused (%s): a new session under seed %d", e, seed)
            self._drop_session()
            self._create(seed)
            return
        self.seed = s.seed
        lockstep.wait_lease(leases, self.frame_timeout)

    def step(self, wheels: Mapping[str, tuple[float, float]]) -> dict[str, Frame]:
        """Answer the open tick with ``wheels``; the frames of the next tick."""
        self.send(wheels)
        return self.receive()

    def send(self, wheels: Mapping[str, tuple[float, float]]) -> None:
        """The first half of :meth:`step`: answer the open tick with ``wheels`` (the session then
        computes the next tick while the caller sends other sessions theirs)."""
        if self.lockstep is None:
            raise EnvError("reset the environment before stepping it")
        self.lockstep.answer(wheels)
        self.tick += 1

    def receive(self) -> dict[str, Frame]:
        """The second half of :meth:`step`: the frames of the tick :meth:`send` moved to."""
        if self.lockstep is None:
            raise EnvError("reset the environment before stepping it")
        return self.lockstep.frames(self.tick, self.frame_timeout)

    def close(self) -> None:
        self._drop_session()
        self.client.close()
        if self._local is not None:
            self._local.stop()
            self._local = None
