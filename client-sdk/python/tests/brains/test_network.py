"""The network's layout (`swarmstep.brains.network`) against the Rust network's."""

from __future__ import annotations

from typing import Any

from swarmstep.brains.network import Layout
from swarmstep.brains.params import parse_params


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
