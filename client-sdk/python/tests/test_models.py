"""One source of truth: the models are the server's /openapi.json, the wire is docs/PROTOCOL.md."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
import typing
from pathlib import Path
from types import ModuleType
from typing import Any

import swarmstep
from swarmstep import Client, models
from swarmstep import protocol as p

PACKAGE = Path(__file__).resolve().parents[1]
PROTOCOL_MD = PACKAGE.parents[1] / "docs" / "PROTOCOL.md"

# operationId -> the Client method that serves it. The web page's own files are not API.
METHODS = {
    "healthz": "health",
    "openapi_json": "openapi",
    "metrics": "metrics",
    "server": "server",
    "patch_session": "set_pace",
    "list_presets": "presets",
    "get_preset": "preset",
    "list_sessions": "sessions",
    "create_session": "create_session",
    "delete_session": "delete_session",
    "get_session": "session",
    "get_config": "config",
    "events": "events",
    "export_list": "exports",
    "export_file": "export",
    "history": "history",
    "pause": "pause",
    "reset": "reset",
    "robots": "robots",
    "robot": "robot",
    "neurons": "neurons",
    "neuron": "neuron",
    "synapses": "synapses",
    "run": "run",
    "list_signals": "signals",
    "post_signal": "signal",
    "step": "step",
    "stream": "stream",
    "summary": "summary",
    "world": "world",
}
NOT_API = {"index", "file"}


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gen_models", PACKAGE / "tools" / "gen_models.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_the_models_are_generated_from_the_servers_openapi_document(client: Client) -> None:
    gen = _generator()
    # The OpenAPI document lists properties alphabetically: BrainParams' serde order comes from
    # a preset as the server writes it.
    text = gen.render(client.openapi(), gen.serde_orders(client.preset(client.presets()[0].name)))
    committed = (PACKAGE / "swarmstep" / "models.py").read_text()
    assert text == committed, (
        "swarmstep/models.py differs from the server's /openapi.json: run "
        "`python3 tools/gen_models.py --url URL` against the current server and commit the result"
    )


def test_every_route_has_a_client_method_returning_its_schema(client: Client) -> None:
    doc = client.openapi()
    operations = {op["operationId"] for ops in doc["paths"].values() for op in ops.values()}
    assert operations - NOT_API == set(METHODS), "a route without a Client method, or the reverse"
    for operation, method in METHODS.items():
        route = models.ROUTES[operation]
        hints = typing.get_type_hints(getattr(Client, method))
        returned = hints["return"]
        name = getattr(returned, "__name__", None) or str(returned)
        if route.response is None:
            assert returned is type(None), operation
        elif route.response == "text/event-stream":
            assert returned is swarmstep.EventStream, operation
        elif route.response.startswith("list["):
            inner = typing.get_args(returned)
            assert inner and inner[0].__name__ == route.response[5:-1], (operation, returned)
        elif operation in ("export_file", "metrics"):
            assert returned is str  # CSV, SVG or JSON; OpenMetrics: as text
        else:
            expected = "dict" if route.response == "dict[str, Any]" else route.response
            # The schema's class, or a subclass that types what the route always fills
            # (`neuron`: a NeuronSnapshot with its trace).
            names = [c.__name__ for c in getattr(returned, "__mro__", [returned])]
            assert expected in names, (operation, name, route.response)


def _doc_examples() -> list[dict[str, Any]]:
    """The JSON examples of docs/PROTOCOL.md that are whole messages of this version."""
    out = []
    for block in re.findall(r"```json\n(.*?)```", PROTOCOL_MD.read_text(), re.S):
        text = block.replace("…", "")
        text = re.sub(r'"\.\.\.": "[^"]*"', '"x": 1', text)
        text = re.sub(r"\"0f2c\(64 lowercase hex digits\)\"", '"' + "0" * 64 + '"', text)
        text = text.replace("BRAIN_SNAPSHOT", "{}")
        try:
            value = json.loads(text)
        except ValueError:
            continue
        if isinstance(value, dict) and value.get("protocol_version") == p.PROTOCOL_VERSION:
            out.append(value)
    return out


def test_the_protocol_documents_examples_decode_and_our_messages_have_their_keys() -> None:
    examples = _doc_examples()
    by_shape = {frozenset(e): e for e in examples}
    claim = next(e for e in examples if "take_over" in e)
    session, brain = claim["session"], claim["brain"]
    ours = p.claim(session, brain, claim["robots"], False, claim["key_share"])
    assert json.loads(ours) == claim

    reply = next(e for e in examples if "setups" in e)
    accepted = p.ClaimReply.from_json(reply, session, brain)
    setups = accepted.setups
    assert setups[0].robot == "r1" and setups[0].colours == ["blue", "yellow", "red", "violet"]
    assert accepted.key_share is not None and p.is_key_share(accepted.key_share)

    lease = next(e for e in examples if "challenge" in e)
    query = p.LeaseQuery.from_json(lease, session, brain)
    assert [entry.robot for entry in query.leases] == ["r1", "r2"] and query.reason == "attach"
    answer = next(e for e in examples if "answer" in e)
    assert json.loads(p.lease_reply(session, brain, query.challenge, ["r1", "r2"])) == answer

    frames = next(e for e in examples if "frames" in e)
    tick = p.TickQuery.from_json(frames, session, brain)
    frame = tick.frames[0]
    assert isinstance(frame, p.Frame) and frame.signals == [1.0] and frame.epoch == 1
    commands = next(e for e in examples if "commands" in e)
    c = commands["commands"][0]
    built = p.command(c["tick"], c["robot"], c["epoch"], c["left"], c["right"], c["bias"])
    assert json.loads(p.tick_reply(session, brain, 42, [built], [])) == commands

    digests = next(e for e in examples if "digests" in e)
    ours = json.loads(p.digests_reply(session, brain, digests["digests"], digests["refused"]))
    assert ours == digests
    snapshot = next(e for e in examples if "snapshot" in e)
    ours = json.loads(p.snapshot_reply(session, brain, "r1", 1, {}, None))
    assert set(ours) == set(snapshot)
    rejection = p.Rejection.from_json(next(e for e in examples if "rejected" in e), session, brain)
    assert rejection.tick == 42
    assert rejection.rejected[0].message.startswith("motor command refused")
    assert (
        len(by_shape) >= 9
    )  # claim, claim reply, lease query and answer, tick, reply, digest, snapshot, rejection


def test_signatures_are_hmac_sha256_over_kind_session_brain_and_body() -> None:
    import hashlib
    import hmac

    key, session, brain = "00" * 16, "s1", "5d41402abc4b2a76b9719d911017c592"
    body = b'{"x":1}'
    expected = hmac.new(key.encode(), f"frame {session}/{brain}\n".encode() + body, hashlib.sha256)
    signer = p.Signer(key, session, brain)
    assert signer.sign("frame", body) == expected.hexdigest()
    assert signer.valid("frame", body, expected.hexdigest().encode())
    assert not signer.valid("command", body, expected.hexdigest().encode())
    assert not signer.valid("frame", body, None)
