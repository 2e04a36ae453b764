"""The brains' parameters (`swarmstep.brains.params`) held to the server's `BrainParams`: the
fields, their order, kinds and choices are derived from the generated models, and these tests
fail when the server's BrainParams has something the brains do not handle."""

from __future__ import annotations

import ast
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import pytest

from swarmstep import Client, models
from swarmstep.brains import params
from swarmstep.brains.params import (
    CHOICE_FIELDS,
    FIELDS,
    INTEGER_FIELDS,
    NOT_IMPLEMENTED,
    NUMERIC_FIELDS,
    OTHER_FIELDS,
    UNHANDLED_FIELDS,
    BrainConfigError,
    parse_params,
    reference_json,
)


@pytest.fixture()
def default_config(client: Client) -> Iterator[tuple[str, dict[str, Any]]]:
    """A session whose config gave `brain: {}`: its id and its config as the server answers it,
    whose `brain` is the server's default BrainParams, every field filled in."""
    config = client.preset(client.presets()[0].name)
    config["brain"] = {}
    info = client.create_session(config=config)
    try:
        yield info.id, client.config(info.id)
    finally:
        client.delete_session(info.id)


def test_fields_are_in_the_order_the_server_writes_brain_params(
    client: Client, default_config: tuple[str, dict[str, Any]]
) -> None:
    # serde writes every field, in the struct's order: a preset's brain and a session's config
    # (here one that gave none) carry them all.
    for preset in client.presets():
        assert tuple(client.preset(preset.name)["brain"]) == FIELDS, preset.name
    _, config = default_config
    assert tuple(config["brain"]) == FIELDS


def test_reference_json_is_the_text_serde_writes(
    client: Client, default_config: tuple[str, dict[str, Any]]
) -> None:
    # The server answers with serde_json's compact text, the one the Rust brain's state hash
    # covers: the brain's part of it is `reference_json` of the decoded object, byte for byte.
    sid, config = default_config
    text = client.request("get_config", params={"id": sid}).text
    assert '"brain":' + reference_json(config["brain"]) in text
    for preset in client.presets():
        text = client.request("get_preset", params={"name": preset.name}).text
        brain = client.preset(preset.name)["brain"]
        assert '"brain":' + reference_json(brain) in text, preset.name


def test_every_field_is_of_a_kind_the_brains_handle() -> None:
    kinds = [NUMERIC_FIELDS, INTEGER_FIELDS, tuple(CHOICE_FIELDS), OTHER_FIELDS]
    assert UNHANDLED_FIELDS == (), (
        f"BrainParams fields of no kind the brains handle: {UNHANDLED_FIELDS} (a bool, list or "
        "object field is handled by name in parse_params and listed in OTHER_FIELDS)"
    )
    assert sorted(k for kind in kinds for k in kind) == sorted(FIELDS), "kinds overlap"
    hints = typing.get_type_hints(models.BrainParams)
    for k in OTHER_FIELDS:
        assert k in hints, f"OTHER_FIELDS names {k}, which BrainParams no longer has"
        (t, _) = typing.get_args(hints[k])
        assert t not in (float, int) and typing.get_origin(t) is not Literal, k


def test_kinds_and_choices_are_the_servers_less_what_is_not_implemented(client: Client) -> None:
    schemas = client.openapi()["components"]["schemas"]
    props = schemas["BrainParams"]["properties"]
    assert set(props) == set(FIELDS)
    assert {k for k, s in props.items() if s.get("type") == "number"} == set(NUMERIC_FIELDS)
    assert {k for k, s in props.items() if s.get("type") == "integer"} == set(INTEGER_FIELDS)
    enums = {}
    for k, s in props.items():
        refs = [v["$ref"].rsplit("/", 1)[-1] for v in s.get("oneOf", []) if "$ref" in v]
        if refs and "enum" in schemas[refs[0]]:
            enums[k] = schemas[refs[0]]["enum"]
    assert set(enums) == set(CHOICE_FIELDS)
    for k, choices in enums.items():
        excluded = NOT_IMPLEMENTED.get(k, ())
        assert set(excluded) <= set(choices), f"NOT_IMPLEMENTED names a choice {k} lacks"
        assert CHOICE_FIELDS[k] == tuple(c for c in choices if c not in excluded), k
    assert set(NOT_IMPLEMENTED) <= set(CHOICE_FIELDS)


def test_parse_params_takes_the_servers_default_and_every_preset(
    client: Client, default_config: tuple[str, dict[str, Any]]
) -> None:
    _, config = default_config
    p = parse_params(config["brain"])
    assert p.raw == config["brain"] and set(p.values) == set(NUMERIC_FIELDS)
    for preset in client.presets():
        brain = client.preset(preset.name)["brain"]
        refused = [k for k, cs in NOT_IMPLEMENTED.items() if brain[k] in cs]
        if not refused:
            parse_params(brain)
            continue
        # `team`: the server resolves it before a brain sees it (a remote brain's setup
        # carries `paper`); as given in the preset, the brains refuse it, naming the field.
        with pytest.raises(BrainConfigError, match=rf"brain\.{refused[0]}:"):
            parse_params(brain)


def test_every_field_is_read_by_the_brains_code() -> None:
    # The kinds take any field the generated model has, so this is what keeps a field the
    # brains do not implement from being accepted and ignored: each must be read somewhere in
    # them, as an attribute (`p.izh_a`) or by its name as a key (`v["dt_ms"]`). (A choice added
    # to an enum fails mypy instead, at `params.unhandled`.)
    read: set[str] = set()
    for path in sorted(Path(params.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute):
                read.add(node.attr)
            elif isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
                read.add(str(node.slice.value))
    unread = [k for k in FIELDS if k not in read]
    assert unread == [], f"BrainParams fields no brain reads: {unread}"
