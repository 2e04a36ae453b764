"""Remote brains in Python: subclass :class:`Brain`, hand a factory to :func:`serve`.

``serve`` speaks docs/PROTOCOL.md (version 4) for every robot it is given, in one process: it
claims them, builds one brain per setup, answers the lease queries (attach check, reset,
take-over), steps each brain once per tick and answers a frame sent again with the command it
already sent, answers digest and snapshot queries, and stops when the session ends or its robots
are taken over. Invariant: a brain's ``step`` is called exactly once per tick and lease, in tick
order, always from the thread that called ``serve``.
"""

from __future__ import annotations

import abc
import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from . import protocol as p
from .errors import AttachError, ClaimRefused
from .protocol import Frame, Setup
from .remote import (
    MAX_REJECTIONS,
    SESSION_GRACE,
    LeaseRequest,
    Link,
    RepliesRefused,
    StateRequest,
    TickRequest,
    default_connect,
)

log = logging.getLogger("swarmstep.serve")

# Seconds a failing brain keeps its link open after its last answer, so that answer leaves first.
LINGER = 0.5


class Brain(abc.ABC):
    """A robot's brain. Subclass it and implement :meth:`step`; the other methods are optional.

    ``serve`` builds one per robot with ``brain_factory(setup)`` (a :class:`~swarmstep.Setup`),
    and builds a new one from a fresh setup when the session is reset.
    """

    @abc.abstractmethod
    def step(self, frame: Frame) -> tuple[float, float]:
        """The wheel speeds ``(left, right)`` in m/s for this tick's sensor ``frame``.

        Called once per tick, in order. ``frame.signals`` are the rewards and punishments
        delivered at this tick: apply them after integrating the frame."""

    def biases(self) -> Sequence[float] | None:
        """The module biases after the last step, in the setup's colour order (sent with each
        command for the server's charts and summary), or None."""
        return None

    def digest(self) -> str | None:
        """A SHA-256 (64 lowercase hex digits) over every bit of state that determines this
        brain's future, or None if it keeps none (the session's ``state_hash`` then leaves this
        robot out and says so)."""
        return None

    def snapshot(self, trace: str | None = None) -> Mapping[str, Any] | None:
        """The brain's state as ``GET …/neurons`` shows it (docs/PROTOCOL.md, BRAIN_SNAPSHOT):
        ``neurons`` and ``synapses``, with the membrane-potential trace of the neuron named
        ``trace``. ``tick``, ``colours`` and ``bias`` are filled in when missing. None: this
        brain has nothing to show (the route answers 502 ``brain_unavailable``)."""
        return None

    def close(self) -> None:
        """Called when the robot is no longer this brain's (taken over, reset, or the end)."""


BrainFactory = Callable[[Setup], Brain]


@dataclass
class ServeResult:
    """How :func:`serve` ended: ``reason`` is ``session_ended``, ``taken_over``, ``ticks``
    (the ``ticks`` limit) or ``stopped`` (the ``stop`` event); ``ticks`` counts the ticks it
    stepped, ``frames`` the frames (one per robot and tick)."""

    reason: str
    brain: str
    robots: list[str]
    ticks: int
    frames: int


@dataclass
class _Held:
    """One robot this process serves: its brain, lease epoch, and the last command it sent."""

    setup: Setup
    brain: Brain
    epoch: int | None = None
    last_tick: int | None = None
    last_command: dict[str, Any] | None = field(default=None, repr=False)


class _Host:
    """The robots of one brain process and their brains; answers the Link's requests."""

    def __init__(self, factory: BrainFactory, link: Link) -> None:
        self.factory = factory
        self.link = link
        self.held: dict[str, _Held] = {}
        self.ticks = 0
        self.frames = 0
        self.attached = False
        self.taken_over = False
        self.failure: BaseException | None = None
        #: Replies refused by the server since the last tick it took, and the last tick refused.
        self.rejections = 0
        self.rejected_tick: int | None = None

    def build(self, setup: Setup, epoch: int | None) -> None:
        old = self.held.pop(setup.robot, None)
        if old is not None:
            old.brain.close()
        brain = self.factory(setup)
        if not isinstance(brain, Brain):
            raise TypeError(
                f"brain_factory returned {type(brain).__name__}, not a swarmstep.Brain subclass"
            )
        self.held[setup.robot] = _Held(setup, brain, epoch)

    def reclaim(self, robots: Sequence[str] | None) -> None:
        """Claim the robots again (the session's token came back): robots already held keep
        their brains, others get one built from their setup."""
        claimed = list(robots) if robots is not None else None
        try:
            setups = self.link.claim(claimed, take_over=False)
        except ClaimRefused as e:
            if e.code != "held":
                raise
            log.info("brain %s: %s", self.link.brain, e)
            self.taken_over = True
            return
        for setup in setups:
            held = self.held.get(setup.robot)
            if held is None:
                self.build(setup, None)
            elif held.last_tick is not None and setup.tick - held.last_tick not in (0, 1):
                # Starting it afresh would change the run without a word.
                raise AttachError(
                    f"robot {setup.robot}: session {self.link.session} came back at tick "
                    f"{setup.tick}, but this brain has processed tick {held.last_tick} and cannot "
                    "go back; start a new brain process (take_over=True) to serve it from a "
                    "fresh brain"
                )
        log.info("brain %s claimed its robots of %s again", self.link.brain, self.link.session)

    def drop(self, robot: str) -> None:
        held = self.held.pop(robot, None)
        if held is not None:
            held.brain.close()

    def close(self) -> None:
        for robot in list(self.held):
            self.drop(robot)

    # -- lease ---------------------------------------------------------------------------------
    def on_lease(self, request: LeaseRequest) -> None:
        lease = request.lease
        listed = {entry.robot for entry in lease.leases}
        for robot in [r for r in self.held if r not in listed]:
            log.info(
                "%s of %s is no longer this brain's (%s)", robot, self.link.session, lease.reason
            )
            self.drop(robot)
        for entry in lease.leases:
            if entry.setup is not None:
                self.build(entry.setup, entry.epoch)
            elif entry.robot in self.held:
                self.held[entry.robot].epoch = entry.epoch
            else:
                # A lease of a robot this process never had a setup for: it cannot serve it.
                log.warning(
                    "lease of %s without a setup, and this brain has none: not served", entry.robot
                )
        robots = sorted(self.held)
        self.link.answer_lease(request, robots)
        if not robots:
            self.taken_over = True
            return
        if not self.attached or lease.reason != "attach":
            log.info(
                "brain %s serves %s of %s (%s)",
                self.link.brain,
                ", ".join(robots),
                self.link.session,
                lease.reason or "lease",
            )
        self.attached = True

    # -- rejections ----------------------------------------------------------------------------
    def on_rejection(self, r: p.Rejection) -> None:
        """Say the server's reasons at once; after :data:`MAX_REJECTIONS` in a row, give up."""
        for x in r.rejected:
            log.error(
                "the server refused the reply of %s for tick %d: %s", x.robot, r.tick, x.message
            )
        self.rejections += 1
        self.rejected_tick = r.tick
        if self.rejections >= MAX_REJECTIONS:
            last = r.rejected[-1].message if r.rejected else "(no reason given)"
            raise RepliesRefused(self.rejections, last)

    # -- tick ----------------------------------------------------------------------------------
    def on_tick(self, request: TickRequest) -> None:
        query = request.tick
        if self.rejected_tick is not None and query.tick > self.rejected_tick:
            # The server went on past the tick it refused: it took a reply since.
            self.rejections = 0
            self.rejected_tick = None
        commands: list[dict[str, Any]] = []
        refused: list[dict[str, Any]] = []
        stepped = False
        for frame in query.frames:
            if isinstance(frame, p.BadFrame):
                if frame.robot is not None and frame.epoch is not None:
                    refused.append(p.refusal(frame.robot, frame.epoch, query.tick, frame.message))
                continue
            answer, why = self._command(frame)
            if answer is not None:
                commands.append(answer)
                stepped = stepped or why == "stepped"
            else:
                refused.append(p.refusal(frame.robot, frame.epoch, frame.tick, why))
        self.link.answer_tick(request, commands, refused)
        if stepped:
            self.ticks += 1

    def _command(self, frame: Frame) -> tuple[dict[str, Any] | None, str]:
        held = self.held.get(frame.robot)
        if held is None:
            return None, f"this brain does not hold {frame.robot}"
        if held.epoch != frame.epoch:
            return (
                None,
                f"epoch {frame.epoch} is not this brain's lease of {frame.robot} ({held.epoch})",
            )
        if held.last_tick is not None:
            if frame.tick == held.last_tick and held.last_command is not None:
                # The same frame again (the reply was not taken, or a restarted server restored
                # the tick before it): the same command, under the lease it has now.
                return {**held.last_command, "epoch": frame.epoch}, "again"
            if frame.tick < held.last_tick:
                return None, f"tick {frame.tick} is before this brain's last tick {held.last_tick}"
        if self.failure is not None:
            return None, f"the brain of {frame.robot} failed: {self.failure!r}"
        try:
            left, right = p.wheels(held.brain.step(frame), frame.robot)
            bias = p.biases(held.brain.biases(), len(held.setup.colours), frame.robot)
        except Exception as e:
            self.failure = e
            return None, f"the brain of {frame.robot} raised {e!r}"
        command = p.command(frame.tick, frame.robot, frame.epoch, left, right, bias)
        held.last_tick, held.last_command = frame.tick, command
        self.frames += 1
        return command, "stepped"

    # -- state ---------------------------------------------------------------------------------
    def on_state(self, request: StateRequest) -> None:
        q = request.state
        s, b = self.link.session, self.link.brain
        if q.what == "snapshot":
            robot = q.robot or ""
            held = self.held.get(robot)
            if held is None:
                body = p.snapshot_reply(s, b, robot, 0, None, f"this brain does not hold {robot}")
            else:
                body = p.snapshot_reply(
                    s, b, robot, held.epoch or 0, *self._snapshot(held, q.trace)
                )
            self.link.answer_state(request, body)
            return
        digests: list[dict[str, Any]] = []
        refused: list[dict[str, Any]] = []
        for robot, held in sorted(self.held.items()):
            try:
                digest = held.brain.digest()
            except Exception as e:
                refused.append(
                    {"robot": robot, "epoch": held.epoch or 0, "message": f"digest() raised {e!r}"}
                )
                continue
            if digest is None:
                refused.append(
                    {
                        "robot": robot,
                        "epoch": held.epoch or 0,
                        "message": "this brain keeps no digest",
                    }
                )
            elif not p.is_digest(digest):
                refused.append(
                    {
                        "robot": robot,
                        "epoch": held.epoch or 0,
                        "message": f"digest {digest!r} is not 64 lowercase hex digits",
                    }
                )
            else:
                digests.append(
                    {
                        "robot": robot,
                        "epoch": held.epoch or 0,
                        "tick": held.last_tick,
                        "digest": digest,
                    }
                )
        self.link.answer_state(request, p.digests_reply(s, b, digests, refused))

    def _snapshot(self, held: _Held, trace: str | None) -> tuple[dict[str, Any] | None, str | None]:
        try:
            snap = held.brain.snapshot(trace)
        except Exception as e:
            return None, f"snapshot() raised {e!r}"
        if snap is None:
            return None, "this brain has no neurons to show"
        out = dict(snap)
        out.setdefault("tick", held.last_tick)
        out.setdefault("colours", list(held.setup.colours))
        if "bias" not in out:
            biases = held.brain.biases()
            out["bias"] = [float(x) for x in biases] if biases is not None else []
        return out, None


def serve(
    brain_factory: BrainFactory,
    *,
    session: str,
    key: str | None = None,
    connect: str | Sequence[str] | None = None,
    robots: Sequence[str] | None = None,
    take_over: bool = False,
    brain_id: str | None = None,
    ticks: int | None = None,
    give_up: float = 60.0,
    session_grace: float = SESSION_GRACE,
    stop: threading.Event | None = None,
) -> ServeResult:
    """Serve ``robots`` of ``session`` (default: every remote robot of it) with brains built by
    ``brain_factory(setup)``, until the session ends.

    ``key`` is the session's ``attach_key`` (default ``$SWARMSTEP_ATTACH_KEY``); ``connect`` the
    Zenoh endpoint(s) of the server or of a router (default ``$SWARMSTEP_ZENOH``, else
    ``tcp/127.0.0.1:7447``). ``take_over=True`` replaces the robots'
    current owners (a hung or restarted brain) instead of being refused with ``held``.
    ``ticks`` stops after that many ticks; ``stop`` (an event set from another thread) stops
    at once. Connecting and claiming are retried for ``give_up`` seconds; a dropped connection
    is resumed; the session counts as ended once its token has been missing for
    ``session_grace`` seconds while connected.

    Raises :class:`~swarmstep.ClaimRefused` or :class:`~swarmstep.AttachError` when the server
    refuses the brain, and re-raises an exception of a brain's ``step`` or ``biases`` (after
    refusing that frame; ``biases`` must give one finite value per colour of the setup), so a
    broken brain stops loudly. Each reply the server refuses is logged at once with the server's
    reason (logger ``swarmstep.serve``, level ERROR); after ``MAX_REJECTIONS`` (10) in a row,
    ``serve`` raises :class:`~swarmstep.remote.RepliesRefused`.
    """
    import os

    key = key if key is not None else os.environ.get("SWARMSTEP_ATTACH_KEY", "")
    link = Link(
        connect or default_connect(),
        session,
        key,
        brain_id=brain_id,
        give_up=give_up,
        session_grace=session_grace,
    )
    host = _Host(brain_factory, link)
    reason = "stopped"
    try:
        link.open()
        for setup in link.claim(list(robots) if robots is not None else None, take_over):
            host.build(setup, None)
        link.start()
        while True:
            if stop is not None and stop.is_set():
                reason = "stopped"
                break
            if link.returned.is_set():
                link.returned.clear()
                host.reclaim(robots)
                if host.taken_over:
                    reason = "taken_over"
                    break
            while not link.rejections.empty():
                host.on_rejection(link.rejections.get_nowait())
            request = link.next(0.25)
            if request is None:
                if link.session_ended():
                    reason = "session_ended"
                    log.info("session %s ended", session)
                    break
                continue
            if isinstance(request, LeaseRequest):
                host.on_lease(request)
                if host.taken_over:
                    reason = "taken_over"
                    log.info("brain %s: its robots were taken over", link.brain)
                    break
            elif isinstance(request, TickRequest):
                host.on_tick(request)
                if host.failure is not None:
                    # Leave (no more queries reach this brain), then let the refusal just sent
                    # go out before the link closes: closing at once can drop it, and the
                    # server would see the brain go without its reason.
                    link.detach()
                    time.sleep(LINGER)
                    raise host.failure
                if ticks is not None and host.ticks >= ticks:
                    reason = "ticks"
                    break
            else:
                host.on_state(request)
        return ServeResult(reason, link.brain, sorted(host.held), host.ticks, host.frames)
    finally:
        link.close()
        host.close()
