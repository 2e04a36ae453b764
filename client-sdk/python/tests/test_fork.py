"""The package under ``fork``: an HTTP client's pool is per process, Gymnasium's async vector env
forks after the parent made an environment, and a child forked after the parent used Zenoh gets
a ForkError naming ``spawn`` instead of a session that hangs."""

from __future__ import annotations

import json
import multiprocessing
import multiprocessing.connection
import subprocess
import sys
from pathlib import Path
from typing import Any

from swarmstep import Client, LocalServer

CHILD = Path(__file__).resolve().parent / "fork_child.py"
ROUNDS = 200


def scenario(name: str, server: LocalServer) -> dict[str, Any]:
    """Run one scenario of fork_child.py in a fresh interpreter and return what it printed."""
    done = subprocess.run(
        [sys.executable, str(CHILD), name, server.url, server.zenoh],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


def test_an_async_vector_env_forks_after_the_parent_made_and_closed_an_env(
    server: LocalServer,
) -> None:
    out = scenario("made", server)
    assert "distance" in out["spaces"]
    assert len(out["forked"]) == 21
    # The first forked environment is the same run as seed 11 in the parent: the same bits
    # (through JSON, which keeps every float32 exactly).
    assert out["forked"] == out["single"]


def test_a_fork_after_the_parent_used_zenoh_is_refused_and_spawn_works(
    server: LocalServer,
) -> None:
    out = scenario("used", server)
    assert "forked" not in out, "a forked child used the parent's Zenoh runtime"
    kind, message = out["forked_error"]
    assert kind == "ForkError"
    assert "spawn" in message and "vector_kwargs={'context': 'spawn'}" in message
    assert out["spawned"] == out["single"]


def _child_queries(client: Client, id: str, rounds: int, out: Any, go: Any) -> None:
    try:
        go.wait(60)
        seen = {client.session(id).id for _ in range(rounds)}
        out.send(("ok", sorted(seen), client.health().status))
    except Exception as e:  # reported to the parent, which fails the test
        out.send(("err", repr(e), ""))


def test_a_client_used_before_a_fork_gives_each_process_its_own_answers(
    server: LocalServer,
) -> None:
    with Client(server.url) as client:
        a = client.create_session("paper-sim1").id
        b = client.create_session("paper-sim1").id
        assert client.session(a).id == a  # a pooled connection, open at the fork
        ctx = multiprocessing.get_context("fork")
        theirs, ours = ctx.Pipe(duplex=False)
        go = ctx.Barrier(2)
        child = ctx.Process(target=_child_queries, args=(client, b, ROUNDS, ours, go))
        child.start()
        # Both processes query at once: with one shared socket, answers would cross.
        go.wait(60)
        seen = {client.session(a).id for _ in range(ROUNDS)}
        assert theirs.poll(300), "no word from the child"
        status, child_seen, health = theirs.recv()
        child.join(60)
        assert status == "ok", child_seen
        assert child_seen == [b] and health == "ok"
        assert seen == {a}
        assert child.exitcode == 0
        # The parent's pool still works after the child has gone.
        assert client.session(a).id == a
        client.delete_session(a)
        client.delete_session(b)
