"""swarmstep.Brain and swarmstep.serve against a real server over real Zenoh (loopback)."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

import swarmstep
from swarmstep import Client, Frame, LocalServer, ServeResult, Setup

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "python" / "braitenberg.py"


class Circler(swarmstep.Brain):
    """Deterministic: drives a circle, slower while it sees a target; counts its ticks."""

    built: list[Setup] = []

    def __init__(self, setup: Setup) -> None:
        Circler.built.append(setup)
        self.setup = setup
        self.ticks: list[int] = []
        self.signals = 0.0

    def step(self, frame: Frame) -> tuple[float, float]:
        self.ticks.append(frame.tick)
        self.signals += frame.signal
        seen = sum(sum(c.vision) for c in frame.colours)
        return 0.12 - 0.05 * min(seen, 1.0), 0.08

    def biases(self) -> list[float]:
        return [20.0 + self.signals] * len(self.setup.colours)

    def digest(self) -> str:
        state = repr((self.setup.robot, self.setup.seed, self.ticks[-1:], self.signals))
        return hashlib.sha256(state.encode()).hexdigest()

    def snapshot(self, trace: str | None = None) -> Mapping[str, Any]:
        neuron: dict[str, Any] = {
            "name": "N", "role": "motor", "module": None, "v": -65.0, "u": 0.0, "bias": 0.0,
            "input": 0.0, "spikes_last_step": 0, "spikes_total": len(self.ticks),
            "spike_times_ms": [],
        }  # fmt: skip
        if trace == "N":
            neuron |= {"trace": [-65.0, -64.0], "trace_dt_ms": 1.0}
        return {"neurons": [neuron], "synapses": []}


class NoDigest(Circler):
    def digest(self) -> None:  # type: ignore[override]
        return None


class Serving:
    """``serve`` in a thread of this test, stopped at the end."""

    def __init__(self, factory: Callable[[Setup], swarmstep.Brain], **kw: Any) -> None:
        self.stop = threading.Event()
        self.result: ServeResult | None = None
        self.error: BaseException | None = None

        def run() -> None:
            try:
                self.result = swarmstep.serve(factory, stop=self.stop, **kw)
            except BaseException as e:
                self.error = e

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def join(self, timeout: float = 20.0) -> ServeResult:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "serve did not return"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result

    def close(self) -> None:
        self.stop.set()
        self.thread.join(10)


@pytest.fixture()
def serving() -> Iterator[list[Serving]]:
    started: list[Serving] = []
    yield started
    for s in started:
        s.close()


def remote_session(client: Client, robots: list[str], seed: int | None = None) -> swarmstep.Session:
    return client.create_session(
        "paper-sim1", seed=seed, brains=dict.fromkeys(robots, "remote"),
        remote={"deadline": "wait", "timeout_ms": 5000},
    )  # fmt: skip


def wait_status(client: Client, id: str, status: str, timeout: float = 30.0) -> swarmstep.Session:
    deadline = time.monotonic() + timeout
    while True:
        s = client.session(id)
        if s.status == status:
            return s
        assert time.monotonic() < deadline, f"{id} never got to {status}: {s.status} {s.reason}"
        time.sleep(0.02)


def advance(client: Client, id: str, ticks: int) -> None:
    """Run ``ticks`` more ticks and wait for them, bounded (a brain that never answers fails the
    test instead of hanging it)."""
    client.run(id, until={"ticks": client.session(id).tick + ticks})
    s = client.wait(id, timeout=60)
    assert s.status == "finished", (s.status, s.reason)


def counters(client: Client, id: str, robot: str) -> dict[str, Any]:
    brains = client.session(id).raw["brains"]
    return dict(brains[robot])


def test_a_brain_subclass_drives_a_robot_with_no_rejected_messages(
    client: Client, server: LocalServer, serving: list[Serving]
) -> None:
    s = remote_session(client, ["r1"])
    before = client.robot(s.id, "r1")
    serving.append(
        b := Serving(Circler, session=s.id, robots=["r1"], key=s.attach_key, connect=server.zenoh)
    )
    wait_status(client, s.id, "paused")
    advance(client, s.id, 30)
    c = counters(client, s.id, "r1")
    assert (c["replies"], c["rejects"], c["stale"], c["timeouts"], c["foreign"]) == (
        30,
        0,
        0,
        0,
        0,
    ), c
    assert c["attached"] and c["brain"] and c["epoch"] >= 1
    after = client.robot(s.id, "r1")
    assert abs(after.x - before.x) + abs(after.y - before.y) > 0.01
    assert after.bias == dict.fromkeys(s.colours, 20.0)  # the brain's biases() reach the server
    # The brain's snapshot is what the neuron routes serve; its digest feeds the summary.
    neurons = client.neurons(s.id, "r1")
    assert [n.name for n in neurons.neurons] == ["N"] and neurons.tick == 29
    assert neurons.neurons[0].spikes_total == 30
    assert client.neuron(s.id, "r1", "N").trace == [-65.0, -64.0]
    summary = client.summary(s.id)
    assert summary.raw.get("state_hash_complete") is True, summary.raw
    # The session going away ends serve, cleanly.
    client.delete_session(s.id)
    result = b.join(20)
    assert (result.reason, result.ticks, result.frames, result.robots) == (
        "session_ended",
        30,
        30,
        ["r1"],
    )


def test_the_same_seed_gives_the_same_state_hash_and_a_brain_without_digest_is_named(
    client: Client, server: LocalServer, serving: list[Serving]
) -> None:
    hashes = []
    for factory in (Circler, Circler, NoDigest):
        s = remote_session(client, ["r1"], seed=5)
        serving.append(
            Serving(factory, session=s.id, robots=["r1"], key=s.attach_key, connect=server.zenoh)
        )
        client.run(s.id, until={"ticks": 60})
        assert client.wait(s.id, timeout=60).status == "finished"
        summary = client.summary(s.id).raw
        hashes.append(
            (
                summary["state_hash"],
                summary.get("state_hash_complete"),
                summary.get("state_hash_missing"),
            )
        )
        client.delete_session(s.id)
    assert hashes[0] == hashes[1] and hashes[0][1] is True
    assert hashes[2][1] is False and hashes[2][2] == ["r1"] and hashes[2][0] != hashes[0][0]


def test_one_process_serves_every_remote_robot_and_a_reset_rebuilds_the_brains(
    client: Client, server: LocalServer, serving: list[Serving]
) -> None:
    s = remote_session(client, ["r1", "r2"], seed=3)
    Circler.built.clear()
    serving.append(b := Serving(Circler, session=s.id, key=s.attach_key, connect=server.zenoh))
    wait_status(client, s.id, "paused")
    advance(client, s.id, 25)
    first = client.summary(s.id).state_hash
    r1, r2 = counters(client, s.id, "r1"), counters(client, s.id, "r2")
    assert r1["brain"] == r2["brain"] and r1["replies"] == r2["replies"] == 25
    assert sorted(x.robot for x in Circler.built) == ["r1", "r2"]
    client.reset(s.id)
    wait_status(client, s.id, "paused")
    assert sorted((x.robot, x.tick) for x in Circler.built[2:]) == [("r1", 0), ("r2", 0)]
    assert counters(client, s.id, "r1")["epoch"] == r1["epoch"] + 1
    advance(client, s.id, 25)
    assert client.summary(s.id).state_hash == first  # a fresh brain from tick 0: the same run
    client.delete_session(s.id)
    assert b.join(20).robots == ["r1", "r2"]


def example(server: LocalServer, s: swarmstep.Session, *more: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(EXAMPLE.parents[2] / "python"))
    return subprocess.Popen(
        [sys.executable, str(EXAMPLE), "--connect", server.zenoh, "--session", s.id,
         "--robots", "r1", "--key", s.attach_key, *more],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )  # fmt: skip


def test_a_killed_brain_is_replaced_by_a_restarted_one_and_a_hung_one_by_taking_over(
    client: Client, server: LocalServer
) -> None:
    s = remote_session(client, ["r1"])
    procs = [example(server, s)]
    try:
        wait_status(client, s.id, "paused")
        advance(client, s.id, 10)
        procs[0].kill()  # killed; restarted at once, before the server may have seen it go
        procs[0].wait()
        procs.append(example(server, s, "--take-over"))
        advance(client, s.id, 10)
        c = counters(client, s.id, "r1")
        assert c["replies"] == 20 and c["rejects"] == 0, c
        # Hung (stopped, its token still there): only a take-over replaces it.
        procs[1].send_signal(signal.SIGSTOP)
        with pytest.raises(swarmstep.ClaimRefused) as refused:
            swarmstep.serve(
                Circler,
                session=s.id,
                robots=["r1"],
                key=s.attach_key,
                connect=server.zenoh,
                give_up=5,
            )
        assert refused.value.code == "held"
        procs.append(example(server, s, "--take-over"))
        advance(client, s.id, 10)
        c = counters(client, s.id, "r1")
        assert c["replaced"] >= 2 and c["rejects"] == 0 and c["replies"] == 30, c
        types = [e.type for e in client.events(s.id).events]
        assert "brain_replaced" in types
        # The fenced brain wakes up, learns from its lease query that r1 is gone, and ends.
        procs[1].send_signal(signal.SIGCONT)
        out, _ = procs[1].communicate(timeout=20)
        assert procs[1].returncode == 0 and "taken_over" in out, out
        advance(client, s.id, 5)
        assert counters(client, s.id, "r1")["replies"] == 35
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait()
    client.delete_session(s.id)


def test_a_wrong_key_and_a_broken_brain_are_stopped_with_their_reason(
    client: Client, server: LocalServer
) -> None:
    s = remote_session(client, ["r1"])
    with pytest.raises(swarmstep.AttachError, match="wrong attach key"):
        swarmstep.serve(
            Circler, session=s.id, robots=["r1"], key="0" * 32, connect=server.zenoh, give_up=5
        )

    class Broken(Circler):
        def step(self, frame: Frame) -> tuple[float, float]:
            if frame.tick == 3:
                raise RuntimeError("no wheels today")
            return super().step(frame)

    client.run(s.id, until={"ticks": 10})
    with pytest.raises(RuntimeError, match="no wheels today"):
        swarmstep.serve(Broken, session=s.id, robots=["r1"], key=s.attach_key, connect=server.zenoh)
    c = counters(client, s.id, "r1")
    assert c["rejects"] >= 1 and "no wheels today" in (c["last_error"] or ""), repr(c)
    assert client.session(s.id).tick == 3  # the tick stays open for a brain that works
    client.delete_session(s.id)


def test_biases_of_the_wrong_length_stop_serve_with_the_reason(
    client: Client, server: LocalServer
) -> None:
    class OneBias(Circler):
        def biases(self) -> list[float]:
            return [20.0]

    s = remote_session(client, ["r1"])
    client.run(s.id, until={"ticks": 10})
    with pytest.raises(ValueError, match=r"returned 1 biases from biases\(\).* colours"):
        swarmstep.serve(
            OneBias, session=s.id, robots=["r1"], key=s.attach_key, connect=server.zenoh
        )
    c = counters(client, s.id, "r1")
    assert c["rejects"] >= 1 and "biases()" in (c["last_error"] or ""), repr(c)
    assert client.session(s.id).tick == 0  # nothing of the broken brain was applied
    client.delete_session(s.id)


def test_the_servers_rejections_are_said_and_serve_gives_up_after_max_rejections(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from swarmstep.brain import _Host
    from swarmstep.protocol import Rejected, Rejection
    from swarmstep.remote import MAX_REJECTIONS, Link, RepliesRefused

    link = Link("tcp/127.0.0.1:9", "s1", "0" * 32)
    host = _Host(Circler, link)
    why = "bias: 1 values for 4 colours: send one bias per colour of the frame"
    notice = Rejection(7, [Rejected("r1", 1, 7, why)])
    with caplog.at_level("ERROR", logger="swarmstep.serve"):
        for _ in range(MAX_REJECTIONS - 1):
            host.on_rejection(notice)
    assert caplog.records[0].getMessage().endswith(why)
    assert len(caplog.records) == MAX_REJECTIONS - 1  # each said at once
    with pytest.raises(RepliesRefused, match="refused 10 replies of this brain in a row"):
        host.on_rejection(notice)


class Counting(Circler):
    """Its wheels depend on how many steps it took, so a tick stepped twice changes every later
    command; it notes the thread of each step and stalls once, at ``STALL_AT``, for longer than
    the session's deadline (the server sends that frame again)."""

    made: list[Counting] = []
    stall: float = 0.0

    def __init__(self, setup: Setup) -> None:
        super().__init__(setup)
        self.threads: list[int] = []
        Counting.made.append(self)

    def step(self, frame: Frame) -> tuple[float, float]:
        self.threads.append(threading.get_ident())
        self.ticks.append(frame.tick)
        if frame.tick == STALL_AT and self.ticks.count(STALL_AT) == 1:
            time.sleep(Counting.stall)
        return 0.05 + 0.01 * (len(self.ticks) % 7), 0.06


STALL_AT = 5


def test_a_brain_steps_once_per_tick_in_the_thread_of_serve_and_a_resent_frame_gets_its_command(
    client: Client, server: LocalServer, serving: list[Serving]
) -> None:
    hashes = []
    for stall in (1.0, 0.0):
        Counting.made.clear()
        Counting.stall = stall
        s = client.create_session(
            "paper-sim1", seed=4, brains={"r1": "remote"},
            remote={"deadline": "wait", "timeout_ms": 200},
        )  # fmt: skip
        serving.append(
            b := Serving(Counting, session=s.id, robots=["r1"], key=s.attach_key,
                         connect=server.zenoh)
        )  # fmt: skip
        wait_status(client, s.id, "paused")
        advance(client, s.id, 20)
        (brain,) = Counting.made
        assert brain.ticks == list(range(20)), brain.ticks  # once per tick, resent or not
        assert set(brain.threads) == {b.thread.ident}  # the thread that called serve
        c = counters(client, s.id, "r1")
        if stall:
            assert c["timeouts"] >= 1, c  # the stalled tick's frame was sent again
        hashes.append(client.summary(s.id).raw["state_hash"])
        client.delete_session(s.id)
    # The resent frame got the command already sent: the run is the one without a stall.
    assert hashes[0] == hashes[1]
