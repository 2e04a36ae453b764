"""Threshold adaptation (`swarmstep.brains.adaptation`) against the Rust brain's own unit
figures (client-sdk/src/adaptation.rs)."""

from __future__ import annotations

from typing import Any

from swarmstep.brains.adaptation import Adaptation
from swarmstep.brains.params import parse_params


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
