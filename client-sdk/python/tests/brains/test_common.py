"""The simulator-independent half (`swarmstep.brains.common`): parameters, layout, noise,
adaptation — against the Rust brain's own unit figures."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest

from swarmstep.brains.common import (
    Adaptation,
    BrainConfigError,
    ChaCha8,
    Layout,
    noise_rng,
    parse_params,
    reference_json,
    rust_f64,
    uniform_pm1,
)


def test_chacha8_keystream_matches_the_published_vector() -> None:
    # ChaCha8, all-zero key and nonce, block 0 (the original ChaCha test vectors).
    rng = ChaCha8(bytes(32))
    words = [rng.next_u32() for _ in range(16)]
    got = b"".join(w.to_bytes(4, "little") for w in words).hex()
    assert got == (
        "3e00ef2f895f40d67f5bb8e81f09a5a12c840ec3ce9a7f3b181be188ef711a1e"
        "984ce172b9216f419f445367456d5619314a42a3da86b001387bfdb80e0cfe42"
    )


def test_next_u64_joins_low_word_first_and_uniform_is_in_range() -> None:
    a, b = ChaCha8(bytes(32)), ChaCha8(bytes(32))
    lo, hi = a.next_u32(), a.next_u32()
    assert b.next_u64() == (hi << 32) | lo
    rng = noise_rng(7, "r1")
    xs = [uniform_pm1(rng) for _ in range(1000)]
    assert all(-1.0 <= x < 1.0 for x in xs) and min(xs) < -0.9 and max(xs) > 0.9
    assert rng.word_pos == 2000
    # Keyed by the robot's name as well as the seed.
    assert uniform_pm1(noise_rng(7, "r1")) != uniform_pm1(noise_rng(7, "r2"))


def test_layout_is_the_reference_network(setup_r1: dict[str, Any]) -> None:
    p = parse_params(setup_r1["brain"])
    lay = Layout(p, ["blue", "yellow", "red", "violet"])
    assert lay.n == 28 and len(lay.snapshot_neurons) == 32 and len(lay.synapses) == 50
    assert [n.name for n in lay.snapshot_neurons][:10] == [
        "CL",
        "CR",
        "DL",
        "DR",
        "TLC_blue",
        "TRC_blue",
        "V0_blue",
        "V1_blue",
        "V2_blue",
        "TaN_blue",
    ]
    assert sum(s.plastic for s in lay.synapses) == 24
    # The pre-trained CS weights, bit for bit.
    assert p.cs_to_visln == (2.0, 30.527125563381123, 30.527125563381123)


def test_adaptation_as_the_rust_unit_tests(brain: dict[str, Any]) -> None:
    p = parse_params(brain)
    a = Adaptation(p, 4)
    a.on_target_spike(0)
    a.on_target_spike(2)
    a.on_target_spike(2)
    assert a.apply_signal(1.0)
    up, down = 20.0 + (1.8 + -0.6), 20.0 + (-0.6 + -0.6)
    assert a.bias == [up, down, up, down] and a.eligibility == [0.0] * 4
    a = Adaptation(p, 4)
    for _ in range(10):
        a.on_target_spike(0)
        a.apply_signal(1.0)
    assert a.bias[1] == 13.999999999999993 and a.bias[0] == 22.0
    a = Adaptation(p, 4)
    a.on_target_spike(3)
    a.apply_signal(0.5)
    assert a.bias == [19.7, 19.7, 19.7, 20.9]
    assert not Adaptation(p, 4).apply_signal(1.0)


@pytest.fixture
def brain(setup_r1: dict[str, Any]) -> dict[str, Any]:
    """The session's BrainParams JSON (paper-sim1), a fresh copy per test."""
    return copy.deepcopy(setup_r1["brain"])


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


def _with(brain: dict[str, Any], rule: str, inactivation: str) -> Any:
    return parse_params({**brain, "adaptation_rule": rule, "inactivation": inactivation})


def _visit(a: Adaptation, k: int) -> None:
    for _ in range(3):
        a.on_target_spike(k)


def test_balanced_none_and_module_rules_as_the_rust_unit_tests(brain: dict[str, Any]) -> None:
    a = Adaptation(_with(brain, "balanced", "module"), 4)
    _visit(a, 0)
    assert a.apply_signal(1.0)
    assert a.bias[0] == 21.8 and a.bias[1:] == [20.0 + 1.0 * (0.0 + -1.8 / 3.0)] * 3
    a = Adaptation(_with(brain, "none", "module"), 4)
    _visit(a, 1)
    assert not a.apply_signal(1.0) and not a.apply_signal(-1.0)
    assert a.bias == [20.0] * 4 and a.eligibility == [0.0] * 4
    for inactivation, charged in (("module", False), ("vision", True)):
        a = Adaptation(_with(brain, "paper", inactivation), 4)
        a.bias[2] = 14.0
        _visit(a, 2)
        assert a.charged(2) == charged, inactivation
        a.bias[2] = 14.000001
        _visit(a, 2)
        assert a.charged(2)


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
