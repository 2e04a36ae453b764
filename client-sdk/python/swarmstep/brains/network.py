"""The network of one robot (client-sdk/src/network/mod.rs): its neurons in the Rust network's
internal order (CL, CR, DL, DR, per colour module TLC, TRC, V0–V2, then VISLN, VISRN, MLN, MRN),
their biases, every synapse in the order the Rust network stores them, the snapshot's neuron
order; the resting point a neuron starts from (`Izhikevich::resting_state`,
client-sdk/src/neuron.rs) and the per-step decay of a synaptic current or an STDP trace.

Invariant: the same layout, weights and start values as the Rust network, bit for bit; how a
window is integrated is each simulator's (`SimulatorBrain`'s subclasses).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .params import Params

CL, CR, DL, DR = 0, 1, 2, 3
AVOID, PER_MODULE = 4, 5
TLC, TRC, V0 = 0, 1, 2


def module_neuron(k: int, role: int) -> int:
    """Internal index of module k's TLC (role 0), TRC (1) or V_j (2 + j)."""
    return AVOID + PER_MODULE * k + role


@dataclass(frozen=True)
class Synapse:
    pre: int
    post: int
    weight: float
    plastic: bool


@dataclass(frozen=True)
class SnapshotNeuron:
    name: str
    role: str
    module: str | None
    #: Internal index of an Izhikevich neuron, or None for a T_aN (then `tan` is its module).
    net: int | None
    tan: int | None


class Layout:
    """The network of one robot with `len(colours)` modules: internal neuron order CL, CR, DL,
    DR, per module TLC, TRC, V0, V1, V2, then VISLN, VISRN, MLN, MRN (`network.rs`); the
    snapshot order, which adds each module's T_aN after its V2; every synapse in the order the
    Rust network stores them (by presynaptic neuron, then as listed)."""

    def __init__(self, p: Params, colours: Sequence[str]):
        k = len(colours)
        self.colours = list(colours)
        self.n = AVOID + PER_MODULE * k + 4
        base = AVOID + PER_MODULE * k
        self.visln, self.visrn, self.mln, self.mrn = base, base + 1, base + 2, base + 3
        bias = [p.sensor_bias] * self.n
        for m in range(k):
            for j in range(3):
                bias[module_neuron(m, V0 + j)] = p.bias_init
        bias[self.visln] = bias[self.visrn] = p.interneuron_bias
        bias[self.mln] = bias[self.mrn] = p.motor_tonic
        self.bias = bias
        self.vision = [[module_neuron(m, V0 + j) for j in range(3)] for m in range(k)]

        o = self
        edges: list[Synapse] = []
        cross = 1.0 - p.avoid_asymmetry
        for pre, own, other, w_exc, w_inh in (
            (CL, o.mln, o.mrn, p.w_contact_exc, p.w_contact_inh),
            (CR, o.mrn, o.mln, p.w_contact_exc, p.w_contact_inh * cross),
            (DL, o.mln, o.mrn, p.w_distance_exc, p.w_distance_inh),
            (DR, o.mrn, o.mln, p.w_distance_exc, p.w_distance_inh * cross),
        ):
            edges += [
                Synapse(pre, own, w_exc, False),
                Synapse(pre, other, w_inh, False),
                Synapse(pre, o.visln, p.w_avoid_vis, False),
                Synapse(pre, o.visrn, p.w_avoid_vis, False),
            ]
        for m in range(k):
            edges.append(Synapse(module_neuron(m, TLC), o.visrn, p.w_target_vis, False))
            edges.append(Synapse(module_neuron(m, TRC), o.visln, p.w_target_vis, False))
            for j in range(3):
                pre = module_neuron(m, V0 + j)
                edges.append(Synapse(pre, o.visln, p.cs_to_visln[j], True))
                edges.append(Synapse(pre, o.visrn, p.cs_to_visrn[j], True))
        edges.append(Synapse(o.visln, o.mln, p.w_vis_motor, False))
        edges.append(Synapse(o.visrn, o.mrn, p.w_vis_motor, False))
        self.synapses = sorted(edges, key=lambda e: e.pre)  # stable, as Rust's sort_by_key

        names = [""] * self.n
        snap: list[SnapshotNeuron] = []

        def push(
            name: str, role: str, module: str | None, net: int | None, tan: int | None
        ) -> None:
            if net is not None:
                names[net] = name
            snap.append(SnapshotNeuron(name, role, module, net, tan))

        push("CL", "contact", None, CL, None)
        push("CR", "contact", None, CR, None)
        push("DL", "distance", None, DL, None)
        push("DR", "distance", None, DR, None)
        for m, c in enumerate(colours):
            push(f"TLC_{c}", "target", c, module_neuron(m, TLC), None)
            push(f"TRC_{c}", "target", c, module_neuron(m, TRC), None)
            for j in range(3):
                push(f"V{j}_{c}", "vision", c, module_neuron(m, V0 + j), None)
            push(f"TaN_{c}", "adaptation", c, None, m)
        push("VISLN", "interneuron", None, o.visln, None)
        push("VISRN", "interneuron", None, o.visrn, None)
        push("MLN", "motor", None, o.mln, None)
        push("MRN", "motor", None, o.mrn, None)
        self.names = names
        self.snapshot_neurons = snap


def resting_state(p: Params, i: float) -> tuple[float, float]:
    """`Izhikevich::resting_state`: the stable fixed point for a constant current `i`, or the
    reset state above the rheobase."""
    k = 5.0 - p.izh_b
    disc = k * k - 0.16 * (140.0 + i)
    v = (-k - math.sqrt(disc)) / 0.08 if disc >= 0.0 else p.izh_c
    return v, p.izh_b * v


def decay_factor(dt: float, tau: float) -> float:
    """`exp(−dt/τ)`, the per-step decay of a synaptic current or an STDP trace. The Rust brain
    takes it from `libm::exp`; both are correctly rounded for these arguments (the replay
    compares the resulting states bit for bit)."""
    return math.exp(-dt / tau)
