"""The Brian2 and the NEST brain in closed loop: each drives paper-sim1 (seed 1) to REWARDS
rewards as the remote brains of both robots against a real `swarmstep serve` over Zenoh on
loopback (protocol 4, through `swarmstep.serve`), with no rejected, stale, foreign or timed-out
message, and the server's neuron routes answer from the simulator's brain. Brian2 is the Rust
brain bit for bit, so its run is the all-local run: the same ticks, the same `state_hash`."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import swarmstep
from swarmstep import Client, LocalServer

ROOT = Path(__file__).resolve().parents[4]
REWARDS = 5
ROBOTS = ["r1", "r2"]
#: Long enough for a first Brian2 window that compiles its code (no resend, no timeout).
TIMEOUT_MS = 300_000


def start_brain(
    simulator: str, server: LocalServer, s: swarmstep.Session, robot: str
) -> subprocess.Popen[str]:
    """`python -m swarmstep.brains.<simulator>` for one robot: one process per robot, so the
    two robots of a tick step at once."""
    env = dict(os.environ)
    env.setdefault("SWARMSTEP_BRIAN2_CACHE", str(ROOT / "target" / "brian2-cache"))
    return subprocess.Popen(
        [sys.executable, "-m", f"swarmstep.brains.{simulator}", "--connect", server.zenoh,
         "--session", s.id, "--robots", robot, "--key", s.attach_key],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )  # fmt: skip


def wait_attached(client: Client, id: str, procs: list[subprocess.Popen[str]]) -> None:
    deadline = time.monotonic() + 300
    while client.session(id).status == "waiting_for_brains":
        for p in procs:
            assert p.poll() is None, p.communicate()[0]
        assert time.monotonic() < deadline, "the brains did not attach"
        time.sleep(0.1)


@pytest.fixture(scope="module")
def local_run(server: LocalServer) -> Iterator[dict[str, Any]]:
    """paper-sim1, seed 1, with the Rust brains in the server, to REWARDS rewards: its summary
    and r1's neurons at the end."""
    with Client(server.url) as client:
        s = client.create_session("paper-sim1", seed=1)
        client.run(s.id, until={"rewards": REWARDS}, max_ticks=2000)
        assert client.wait(s.id, timeout=120).status == "finished"
        yield {
            "summary": client.summary(s.id).raw,
            "neurons": client.neurons(s.id, "r1").raw,
        }
        client.delete_session(s.id)


@pytest.mark.parametrize("simulator", ["brian2", "nest"])
def test_the_simulator_brain_drives_paper_sim1_as_both_remote_brains(
    simulator: str, client: Client, server: LocalServer, local_run: dict[str, Any]
) -> None:
    s = client.create_session(
        "paper-sim1", seed=1, brains=dict.fromkeys(ROBOTS, "remote"),
        remote={"deadline": "wait", "timeout_ms": TIMEOUT_MS},
    )  # fmt: skip
    procs = [start_brain(simulator, server, s, r) for r in ROBOTS]
    try:
        wait_attached(client, s.id, procs)
        client.run(s.id, until={"rewards": REWARDS}, max_ticks=2000)
        done = client.wait(s.id, timeout=1200)
        assert done.status == "finished", (done.status, done.reason)
        summary = client.summary(s.id).raw
        assert summary["rewards"] >= REWARDS, summary
        # The run's figures (docs/REPLICATION.md's closed-loop table; `pytest -rP` shows them).
        print(simulator, summary["ticks"], summary["cycles"]["lengths"],
              {r["id"]: r["bias"] for r in summary["robots"]})  # fmt: skip
        brains = client.session(s.id).raw["brains"]
        for r in ROBOTS:
            c = brains[r]
            assert c["attached"] and c["replies"] == summary["ticks"], c
            assert (c["rejects"], c["stale"], c["foreign"], c["timeouts"]) == (0, 0, 0, 0), c
        assert summary["state_hash_complete"] is True, summary

        # The inspector's routes, answered by the simulator's brain of r1 (the server has none).
        neurons = client.neurons(s.id, "r1").raw
        want = local_run["neurons"]
        assert [n["name"] for n in neurons["neurons"]] == [n["name"] for n in want["neurons"]]
        assert neurons["tick"] == summary["ticks"] - 1
        mln = client.neuron(s.id, "r1", "MLN")
        assert mln.trace is not None and len(mln.trace) == 300
        assert mln.spikes_total is not None and mln.spikes_total > 0
        synapses = client.synapses(s.id, "r1").raw["synapses"]
        assert sum(x["plastic"] for x in synapses) == 24

        local = local_run["summary"]
        if simulator == "brian2":
            # The Rust brain bit for bit: the same run, to the last bit of every state.
            assert summary["ticks"] == local["ticks"], (summary["ticks"], local["ticks"])
            assert summary["state_hash"] == local["state_hash"]
            assert neurons == want
    finally:
        client.delete_session(s.id)
        outs = []
        for p in procs:
            try:
                outs.append(p.communicate(timeout=30)[0])
            except subprocess.TimeoutExpired:
                p.kill()
                outs.append(p.communicate()[0])
    for p, out in zip(procs, outs, strict=True):
        assert p.returncode == 0 and "session_ended" in out, out


def test_a_brian2_session_reset_and_inspected_mid_run_is_still_the_all_local_run(
    client: Client, server: LocalServer
) -> None:
    """The Brian2 brain runs its windows as one long Brian2 run, which an inspector query stops
    (it runs the last window again) and a reset replaces (the server sends a new setup): 70
    ticks, a neuron query, a reset, 60 ticks, a query, 60 ticks end on the state_hash of 120
    all-local ticks of the same seed, with no message refused."""
    local = client.create_session("paper-sim1", seed=3)
    try:
        client.step(local.id, 120)
        want = client.summary(local.id).state_hash
    finally:
        client.delete_session(local.id)
    s = client.create_session(
        "paper-sim1", seed=3, brains=dict.fromkeys(ROBOTS, "remote"),
        remote={"deadline": "wait", "timeout_ms": TIMEOUT_MS},
    )  # fmt: skip
    procs = [start_brain("brian2", server, s, r) for r in ROBOTS]
    try:
        wait_attached(client, s.id, procs)
        client.step(s.id, 70)
        assert client.neuron(s.id, "r1", "MLN").trace is not None
        client.reset(s.id)
        wait_attached(client, s.id, procs)
        client.step(s.id, 60)
        assert client.neuron(s.id, "r2", "MLN").trace is not None
        client.step(s.id, 60)
        info = client.session(s.id)
        assert info.tick == 120
        summary = client.summary(s.id)
        assert summary.state_hash == want
        for r in ROBOTS:
            c = info.raw["brains"][r]
            assert (c["rejects"], c["stale"], c["foreign"], c["timeouts"]) == (0, 0, 0, 0), c
    finally:
        client.delete_session(s.id)
        for p in procs:
            try:
                p.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
