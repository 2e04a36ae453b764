"""The brains' parameters (`swarmstep.brains.params`) on a recorded setup: what they refuse,
and the JSON text they hash as serde writes it. tests/test_brain_params.py holds the fields to
the server's BrainParams."""

from __future__ import annotations

import json
from typing import Any

import pytest

from swarmstep.brains.params import BrainConfigError, parse_params, reference_json, rust_f64


@pytest.mark.parametrize(
    "change, field",
    [
        ({"adaptation_rule": "fair"}, "brain.adaptation_rule"),
        ({"inactivation": "all"}, "brain.inactivation"),
        ({"exploration": "fly"}, "brain.exploration"),
        ({"scan_steps": 0}, "brain.scan_steps"),
        ({"scan_steps": 1.5}, "brain.scan_steps"),
        ({"scan_speed": 9.0}, "brain.scan_speed"),
        ({"tau_plus": 1.0}, "brain.tau_plus"),
        ({"stdp_gate": "scan"}, "brain.stdp_gate"),
        ({"cs_weights": "random"}, "brain.cs_weights"),
        (
            {"cs_weights": {"explicit": {"to_visln": [1, 2, 99], "to_visrn": [0, 0, 0]}}},
            "brain.cs_weights.explicit.to_visln[2]",
        ),
        ({"dt_ms": float("nan")}, "brain.dt_ms"),
        ({"window_ms": 300.1}, "brain.window_ms"),
        ({"stdp_enabled": "yes"}, "brain.stdp_enabled"),
    ],
)
def test_refuses_what_it_does_not_implement_naming_the_field(
    brain: dict[str, Any], change: dict[str, Any], field: str
) -> None:
    b = {**brain, **change}
    with pytest.raises(BrainConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_params(b)


def test_refuses_a_missing_field(brain: dict[str, Any]) -> None:
    b = dict(brain)
    del b["motor_noise"]
    with pytest.raises(BrainConfigError, match=r"brain\.motor_noise: missing"):
        parse_params(b)


@pytest.mark.parametrize(
    "x, text",
    [
        (20.0, "20.0"),
        (-0.6, "-0.6"),
        (0.0, "0.0"),
        (-0.0, "-0.0"),
        (30.527125563381123, "30.527125563381123"),
        (1e-5, "0.00001"),
        (1.5e-6, "1.5e-6"),
        (1e-9, "1e-9"),
        (1e15, "1000000000000000.0"),
        (1.5e16, "1.5e16"),
        (123.0e20, "1.23e22"),
    ],
)
def test_floats_are_written_as_serde_writes_them(x: float, text: str) -> None:
    assert rust_f64(x) == text


def test_reference_json_is_in_the_rust_field_order(brain: dict[str, Any]) -> None:
    shuffled = dict(reversed(list(brain.items())))
    text = reference_json(shuffled)
    assert text == reference_json(brain)
    assert text.startswith('{"window_ms":300.0,"dt_ms":0.25,')
    assert json.loads(text) == brain
