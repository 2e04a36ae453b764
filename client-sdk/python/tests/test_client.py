"""swarmstep.Client against a real server: every route, typed answers, errors with their field."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

import swarmstep
from swarmstep import ApiError, Client, LocalServer
from swarmstep.models import RewardEvent, TargetReachedEvent


def cli_run(
    binary: Path, seed: int, ticks: int, signals: list[dict[str, object]], tmp: Path
) -> dict[str, Any]:
    """``swarmstep run`` of paper-sim1 to ``ticks`` with a signal log: its --json summary."""
    log = tmp / "signals.json"
    log.write_text(json.dumps(signals))
    out = subprocess.run(
        [str(binary), "run", "--preset", "paper-sim1", "--seed", str(seed), "--max-ticks",
         str(ticks), "--rewards", "100000", "--signals", str(log), "--json"],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def test_summary_hash_equals_the_cli_run_for_the_same_seed_and_signals(
    client: Client, binary: Path, tmp_path: Path
) -> None:
    s = client.create_session("paper-sim1", seed=11)
    assert (s.status, s.tick, s.seed) == ("paused", 0, 11)
    client.step(s.id, 40)
    client.signal(s.id, -1.0, ["r1"])
    client.signal(s.id, 0.5, at_tick=70)
    client.run(s.id, until={"ticks": 120})
    done = client.wait(s.id, timeout=120)
    assert (done.status, done.tick) == ("finished", 120)
    summary = client.summary(s.id)
    log = [r.to_json() for r in client.signals(s.id)]
    assert [(r["tick"], r["value"]) for r in log] == [(40, -1.0), (70, 0.5)]
    reference = cli_run(binary, 11, 120, log, tmp_path)
    assert summary.state_hash == reference["state_hash"]
    assert (summary.ticks, summary.rewards) == (reference["ticks"], reference["rewards"])
    assert summary.raw == reference
    client.delete_session(s.id)


def test_errors_carry_code_message_and_field(client: Client) -> None:
    s = client.create_session("paper-sim1")
    with pytest.raises(ApiError) as e:
        client.step(s.id, 0)
    assert (e.value.status, e.value.code, e.value.field) == (422, "invalid_field", "ticks")
    assert e.value.message.startswith("ticks:")
    with pytest.raises(ApiError) as e:
        client.signal(s.id, 2.0)
    assert (e.value.code, e.value.field) == ("invalid_field", "value")
    with pytest.raises(ApiError) as e:
        client.neurons(s.id, "r1", role="bogus")
    assert (e.value.status, e.value.field) == (422, "role")
    assert "vision" in e.value.message  # it lists the known roles
    with pytest.raises(ApiError) as e:
        client.create_session("paper-sim1", config=client.preset("paper-sim1"))
    assert (e.value.status, e.value.code) == (400, "bad_request")
    bad = client.preset("paper-sim1")
    bad["body"]["radius"] = -1
    with pytest.raises(ApiError) as e:
        client.create_session(config=bad)
    assert (e.value.code, e.value.field) == ("invalid_field", "config.body.radius")
    with pytest.raises(ApiError) as e:
        client.session("s999999")
    assert (e.value.status, e.value.code) == (404, "not_found")
    with pytest.raises(ApiError) as e:
        client.pause(s.id)
    assert (e.value.status, e.value.code) == (409, "wrong_state")
    assert "POST /v1/sessions/" in str(e.value) and "wrong_state" in str(e.value)
    client.delete_session(s.id)


def test_every_inspecting_route_answers_typed(client: Client, tmp_path: Path) -> None:
    assert client.health().status == "ok"
    names = [p.name for p in client.presets()]
    assert {"paper-sim1", "paper-sim2"} <= set(names)
    assert client.preset("paper-sim2")["name"] == "paper-sim2"
    s = client.create_session("paper-sim1", seed=3)
    assert s.id in [x.id for x in client.sessions()]
    assert client.config(s.id)["chain"] == s.colours
    stepped = client.step(s.id, 30)
    assert (stepped.tick, stepped.ticks, stepped.session.status) == (30, 30, "paused")
    assert any(isinstance(e, TargetReachedEvent) for e in stepped.events)
    world = client.world(s.id)
    assert world.tick == 30 and [r.id for r in world.robots] == s.robots
    robots = client.robots(s.id)
    assert [r.id for r in robots] == s.robots
    assert set(client.robot(s.id, "r2").bias) == set(s.colours)
    neurons = client.neurons(s.id, "r1", module="blue", role="vision")
    assert neurons.neurons and all(
        n.module == "blue" and n.role == "vision" for n in neurons.neurons
    )
    name = neurons.neurons[0].name
    one = client.neuron(s.id, "r1", name)
    assert one.name == name and one.trace and one.trace_dt_ms
    assert client.synapses(s.id, "r1").synapses
    page = client.events(s.id, since=0, limit=2)
    assert [e.seq for e in page.events] == [1, 2]
    rest = client.events(s.id, since=2)
    assert rest.events[0].seq == 3 and rest.last_seq == page.last_seq
    client.run(s.id, until={"rewards": 1}, max_ticks=2000)
    assert client.wait(s.id, timeout=120).status == "finished"
    history = client.history(s.id)
    assert len(history.rewards) == 1 and history.cycle_lengths
    assert any(isinstance(e, RewardEvent) for e in client.events(s.id).events)
    files = [f.file for f in client.exports(s.id)]
    assert "bias.csv" in files and "summary.json" in files
    text = client.export(s.id, "bias.csv", tmp_path / "bias.csv")
    assert text.startswith("reward,tick,robot,colour,bias")
    assert (tmp_path / "bias.csv").read_text() == text
    assert (
        json.loads(client.export(s.id, "summary.json"))["state_hash"]
        == client.summary(s.id).state_hash
    )
    reset = client.reset(s.id)
    assert (reset.tick, reset.status) == (0, "paused")
    client.delete_session(s.id)
    assert s.id not in [x.id for x in client.sessions()]


def test_a_run_can_be_paused_and_waited_for(client: Client) -> None:
    s = client.create_session("paper-sim1")
    client.run(s.id, until={"ticks": 1_000_000})
    paused = client.pause(s.id)
    assert paused.status == "paused"
    assert client.wait(s.id, timeout=10).status == "paused"
    client.run(s.id, until={"ticks": paused.tick + 1_000_000})
    with pytest.raises(TimeoutError, match="still running"):
        client.wait(s.id, timeout=0.2)
    client.delete_session(s.id)


def test_a_paced_run_changes_pace_while_it_runs_and_the_server_says_what_it_is(
    client: Client,
) -> None:
    server = client.server()
    assert server.version == client.health().version and server.limits.max_sessions >= 1
    s = client.create_session("paper-sim1")
    running = client.run(s.id, until={"ticks": 1_000_000}, pace=2.0)
    assert running.status == "running" and running.pace == 2.0
    assert client.set_pace(s.id, 0.5).pace == 0.5
    unpaced = client.set_pace(s.id, None)
    assert unpaced.status == "running" and unpaced.pace is None
    client.pause(s.id)
    with pytest.raises(ApiError) as e:
        client.set_pace(s.id, 1.0)
    assert e.value.code == "wrong_state"
    client.delete_session(s.id)


def test_the_stream_yields_typed_messages_and_resumes_after_the_last_event(client: Client) -> None:
    s = client.create_session("paper-sim1")
    client.step(s.id, 40)
    with client.stream(s.id, since=0) as stream:
        first = next(stream)
        assert first.event == "status" and first.data.id == s.id
        seen = []
        for m in stream:
            if m.event == "event":
                seen.append(m.id)
            if len(seen) == 5:
                break
        assert seen == [1, 2, 3, 4, 5]
        assert stream.last_event_id == 5
    with client.stream(s.id, last_event_id=5) as again:
        ids = [m.id for m in _take_events(again, 2)]
    assert ids == [6, 7]
    client.delete_session(s.id)


def _take_events(stream: swarmstep.EventStream, n: int) -> list[swarmstep.StreamMessage]:
    out = []
    for m in stream:
        if m.event == "event":
            out.append(m)
            if len(out) == n:
                break
    return out


def test_the_stream_reconnects_across_a_server_restart_without_losing_events(
    binary: Path, tmp_path: Path
) -> None:
    first = LocalServer(binary, data_dir=tmp_path, zenoh=None).start()
    port = first.url.rsplit(":", 1)[1]
    with Client(first.url) as c:
        s = c.create_session("paper-sim1")
        c.step(s.id, 30)
        stream = c.stream(s.id, since=0, reconnect_timeout=30)
        before = _take_events(stream, 3)
        assert [m.id for m in before] == [1, 2, 3]
        last = c.events(s.id).last_seq
        first.stop()  # graceful: the session is written to the data dir
        second = LocalServer(
            binary, data_dir=tmp_path, zenoh=None, http=f"127.0.0.1:{port}"
        ).start()
        try:
            c.step(s.id, 30)  # events that only the restarted server has
            total = c.events(s.id).last_seq
            assert total > last
            ids = [m.id for m in _take_events(stream, total - 3)]
            assert ids == list(range(4, total + 1))  # every one, once, in order
            assert stream.reconnections >= 1
        finally:
            stream.close()
            second.stop()


def test_a_token_is_asked_for_and_sent(binary: Path) -> None:
    with LocalServer(binary, token="sesame", zenoh=None) as srv:
        with pytest.raises(ApiError) as e, Client(srv.url, token="") as anonymous:
            anonymous.sessions()
        assert (e.value.status, e.value.code) == (401, "unauthorized")
        with Client(srv.url, token="sesame") as c:
            s = c.create_session("paper-sim1")
            with c.stream(s.id) as stream:
                assert next(stream).event == "status"


def test_an_unreachable_server_is_a_transport_error() -> None:
    with (
        Client(f"http://127.0.0.1:{swarmstep.local.free_port()}") as c,
        pytest.raises(swarmstep.TransportError),
    ):
        c.health()


def test_answers_that_break_the_schema_are_refused_by_name() -> None:
    from swarmstep.models import SessionInfo

    with pytest.raises(swarmstep.DecodeError) as e:
        SessionInfo.from_json({"id": "s1", "tick": "seven"})
    assert e.value.where.startswith("SessionInfo.")
    err = ApiError.from_body(502, b"<html>bad gateway</html>", "GET", "/v1/sessions")
    assert (err.status, err.code) == (502, "http_error") and "bad gateway" in err.message


def test_refused_arguments_are_swarmstep_errors_naming_the_argument(
    client: swarmstep.Client,
) -> None:
    s = client.create_session("paper-sim1")
    for bad in (float("nan"), float("inf"), "1"):
        with pytest.raises(swarmstep.UsageError, match=r"^value: a number in \[-1, 1\]") as e:
            client.signal(s.id, bad)  # type: ignore[arg-type]
        assert isinstance(e.value, swarmstep.SwarmstepError) and isinstance(e.value, ValueError)
    with pytest.raises(swarmstep.UsageError, match=r"""robots: .*got the string 'r1'.*\['r1'\]"""):
        client.signal(s.id, 1.0, "r1")  # type: ignore[arg-type]
    with pytest.raises(swarmstep.UsageError, match="robot ids are strings"):
        client.signal(s.id, 1.0, ["r1", 2])  # type: ignore[list-item]
    # A body JSON cannot carry, sent through the generic request.
    with pytest.raises(swarmstep.UsageError, match="not JSON"):
        client.request("post_signal", params={"id": s.id}, body={"value": float("nan")})
    assert client.signals(s.id) == []
    record = client.signal(s.id, 1.0, ("r1",))
    assert record.robots == ["r1"]


def test_one_neuron_is_typed_with_its_trace(client: swarmstep.Client) -> None:
    s = client.create_session("paper-sim1", seed=3)
    client.step(s.id, 2)
    n = client.neuron(s.id, "r1", "V1_blue")
    assert isinstance(n, swarmstep.Neuron) and isinstance(n, swarmstep.models.NeuronSnapshot)
    first: list[float] = n.trace[:5]
    assert len(first) == 5 and n.trace_dt_ms > 0
    assert n.name == "V1_blue"


def test_the_server_says_what_until_takes(client: swarmstep.Client) -> None:
    s = client.create_session("paper-sim1")
    for until in ("rewards", {"rewards": 2, "ticks": 5}):
        with pytest.raises(swarmstep.ApiError) as e:
            client.request("run", params={"id": s.id}, body={"until": until})
        assert e.value.field == "until"
        assert e.value.message.startswith("until: `until` must be an object with one key")
        assert '{"rewards": 40}' in e.value.message
        assert "variant" not in e.value.message and "expected value" not in e.value.message
