"""The simulator-independent half of the paper's brain (docs/MODEL.md §2–4), shared by the
Brian2 and the NEST brain: the parameters a brain accepts, the network's layout (neurons,
synapses, biases, resting points), the sensor encoding, the motor noise stream, threshold
adaptation with the T_aN eligibility traces, the transduction of spike counts into wheel
speeds, and the protocol-facing shell (`step`, `biases`, `digest`, `snapshot`).

Invariant: everything here reproduces the Rust reference brain (`swarmstep_sdk::SpikingBrain`)
bit for bit — the same floating-point operations in the same order, the same ChaCha8 noise
words. Only the integration of the network's window is the simulator's (`SimulatorBrain`'s
abstract methods), so whatever differs between the brains comes from there.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..brain import Brain
from ..protocol import Frame, Setup

# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------

#: Every field of the current `BrainParams` (proto/src/brain.rs), in its order: the order in
#: which serde writes them, which the Rust brain's state digest hashes (`reference_json`).
FIELDS: tuple[str, ...] = (
    "window_ms",
    "dt_ms",
    "trace_dt_ms",
    "izh_a",
    "izh_b",
    "izh_c",
    "izh_d",
    "v_peak",
    "v_floor",
    "g_a",
    "bias_init",
    "bias_min",
    "bias_max",
    "i_ina",
    "delta_vd",
    "delta_vh",
    "tan_charge",
    "tan_threshold",
    "tan_decay",
    "adaptation_rule",
    "inactivation",
    "sensor_bias",
    "contact_current",
    "distance_gain",
    "touch_current",
    "vision_gain",
    "vision_floor",
    "interneuron_bias",
    "motor_tonic",
    "motor_noise",
    "exploration",
    "scan_steps",
    "scan_wander_steps",
    "scan_speed",
    "tau_syn_ms",
    "tau_syn_inh_ms",
    "w_contact_exc",
    "w_contact_inh",
    "avoid_asymmetry",
    "w_distance_exc",
    "w_distance_inh",
    "w_avoid_vis",
    "w_target_vis",
    "w_vis_motor",
    "cs_weights",
    "cs_w_naive",
    "cs_w_max",
    "stdp_enabled",
    "stdp_gate",
    "stdp_a_plus",
    "stdp_a_minus",
    "stdp_tau_plus_ms",
    "stdp_tau_minus_ms",
    "wheel_base_speed",
    "wheel_gain",
    "wheel_max_speed",
)
#: The fields that are whole numbers (`u32` in Rust).
INTEGER_FIELDS: tuple[str, ...] = ("scan_steps", "scan_wander_steps")
#: The fields that name a choice, and the choices these brains implement (all of Rust's).
CHOICE_FIELDS: dict[str, tuple[str, ...]] = {
    "adaptation_rule": ("paper", "balanced", "none"),
    "inactivation": ("vision", "module"),
    "exploration": ("wander", "scan"),
    "stdp_gate": ("always", "target_sensor"),
}
#: The other fields: `cs_weights` and `stdp_enabled`.
OTHER_FIELDS: tuple[str, ...] = ("cs_weights", "stdp_enabled")
#: Every numeric (f64) field, in `FIELDS` order.
NUMERIC_FIELDS: tuple[str, ...] = tuple(
    k
    for k in FIELDS
    if k not in INTEGER_FIELDS and k not in CHOICE_FIELDS and k not in OTHER_FIELDS
)
STDP_GATES = CHOICE_FIELDS["stdp_gate"]


class BrainConfigError(ValueError):
    """The setup asks for something this brain does not implement, or is malformed. The
    message names the field as `brain.<field>` (or `setup.<key>`)."""


class FrameRejected(ValueError):
    """A frame that does not fit this brain (other robot, other colours, stale tick, a value
    out of range). The brain's state is untouched; the caller refuses the frame."""


@dataclass(frozen=True)
class Params:
    """`BrainParams` as the brains use them: every numeric field as a float, plus the
    resolved CS weights and the STDP switches."""

    values: dict[str, float]
    cs_to_visln: tuple[float, float, float]
    cs_to_visrn: tuple[float, float, float]
    stdp_enabled: bool
    stdp_gate: str
    #: The BrainParams JSON exactly as given (hashed by `digest`).
    raw: dict[str, Any] = field(repr=False)
    #: `paper`, `balanced` or `none` (MODEL.md §4).
    adaptation_rule: str = "paper"
    #: `vision` or `module` (MODEL.md §4).
    inactivation: str = "vision"
    #: `wander` or `scan` (MODEL.md §3).
    exploration: str = "wander"
    scan_steps: int = 6
    scan_wander_steps: int = 6

    def __getattr__(self, name: str) -> float:
        try:
            value: float = self.__dict__["values"][name]
            return value
        except KeyError:
            raise AttributeError(name) from None

    @property
    def steps_per_window(self) -> int:
        return round(self.values["window_ms"] / self.values["dt_ms"])

    @property
    def steps_per_sample(self) -> int:
        return round(self.values["trace_dt_ms"] / self.values["dt_ms"])


def _err(name: str, message: str) -> BrainConfigError:
    return BrainConfigError(f"brain.{name}: {message}")


def pretrained_weights_path() -> Path:
    """Where the checked-in pre-trained CS weights are read from: `$SWARMSTEP_PRETRAINED_WEIGHTS`,
    else the package's own `data/pretrained_weights.json`, else the repository's
    `client-sdk/data/pretrained_weights.json` (a source checkout or an editable install)."""
    env = os.environ.get("SWARMSTEP_PRETRAINED_WEIGHTS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for p in (
        here.parent / "data" / "pretrained_weights.json",
        here.parents[2] / "data" / "pretrained_weights.json",
    ):
        if p.is_file():
            return p
    raise BrainConfigError(
        "brain.cs_weights: 'pretrained' needs the checked-in weights "
        "(client-sdk/data/pretrained_weights.json), which are not installed with this package; "
        "set SWARMSTEP_PRETRAINED_WEIGHTS to that file or give explicit weights "
        '({"explicit": {"to_visln": [...], "to_visrn": [...]}})'
    )


def _bits(hexes: Sequence[str]) -> tuple[float, float, float]:
    xs = [struct.unpack("<d", int(h, 16).to_bytes(8, "little"))[0] for h in hexes]
    if len(xs) != 3:
        raise BrainConfigError("pre-trained weights: expected three per interneuron")
    return xs[0], xs[1], xs[2]


def parse_params(brain: Any) -> Params:
    """Check the setup's `brain` (BrainParams JSON) and resolve its CS weights. Refuses, naming
    the field, anything these brains do not implement: an unknown field (a parameter added to
    the Rust brain since), a missing one, a value of another kind."""
    if not isinstance(brain, dict):
        raise BrainConfigError("setup.brain: expected the BrainParams object")
    known = set(FIELDS)
    for k in brain:
        if k not in known:
            raise _err(
                k,
                "this brain does not implement this parameter (it knows the "
                "BrainParams of docs/MODEL.md as of protocol 3; refusing rather "
                "than ignoring it)",
            )
    for k in FIELDS:
        if k not in brain:
            raise _err(k, "missing (the setup carries every BrainParams field)")
    values: dict[str, float] = {}
    for k in NUMERIC_FIELDS:
        x = brain[k]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise _err(k, f"must be a finite number, got {x!r}")
        values[k] = float(x)
    ints: dict[str, int] = {}
    for k in INTEGER_FIELDS:
        x = brain[k]
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < 1 << 32:
            raise _err(k, f"must be a whole number in [0, 2^32), got {x!r}")
        ints[k] = x
    if not isinstance(brain["stdp_enabled"], bool):
        raise _err("stdp_enabled", f"must be true or false, got {brain['stdp_enabled']!r}")
    for k, choices in CHOICE_FIELDS.items():
        if brain[k] not in choices:
            raise _err(k, f"{brain[k]!r} is not one of {choices}")
    gate = brain["stdp_gate"]
    v = values
    for k in (
        "dt_ms",
        "window_ms",
        "trace_dt_ms",
        "tau_syn_ms",
        "tau_syn_inh_ms",
        "stdp_tau_plus_ms",
        "stdp_tau_minus_ms",
        "izh_a",
        "wheel_max_speed",
    ):
        if v[k] <= 0:
            raise _err(k, f"must be > 0, got {v[k]}")
    for k, step in (("window_ms", v["dt_ms"]), ("trace_dt_ms", v["dt_ms"])):
        n = round(v[k] / step)
        if n < 1 or abs(n * step - v[k]) > 1e-9 * v[k]:
            raise _err(k, f"{v[k]} is not a whole multiple of dt_ms = {step}")
    if round(v["window_ms"] / v["dt_ms"]) % round(v["trace_dt_ms"] / v["dt_ms"]):
        raise _err("trace_dt_ms", f"{v['trace_dt_ms']} does not divide window_ms")
    if not 0.0 <= v["tan_decay"] <= 1.0:
        raise _err("tan_decay", f"must lie in [0, 1], got {v['tan_decay']}")
    if v["bias_min"] > v["bias_max"]:
        raise _err("bias_min", "bounds inverted")
    if ints["scan_steps"] == 0:
        raise _err("scan_steps", "must be at least 1 (a scan of no steps is wander)")
    if not 0.0 < v["scan_speed"] <= v["wheel_max_speed"]:
        raise _err("scan_speed", f"must lie in (0, wheel_max_speed], got {v['scan_speed']}")
    cs = brain["cs_weights"]
    if cs == "pretrained":
        path = pretrained_weights_path()
        data = json.loads(path.read_text())
        to_l, to_r = _bits(data["to_visln_bits"]), _bits(data["to_visrn_bits"])
    elif cs == "naive":
        to_l = to_r = (v["cs_w_naive"], v["cs_w_naive"], v["cs_w_naive"])
    elif isinstance(cs, dict) and set(cs) == {"explicit"} and isinstance(cs["explicit"], dict):
        ex = cs["explicit"]
        if set(ex) != {"to_visln", "to_visrn"}:
            raise _err("cs_weights.explicit", "needs exactly to_visln and to_visrn")
        ws = []
        for name in ("to_visln", "to_visrn"):
            w = ex[name]
            if not isinstance(w, list) or len(w) != 3:
                raise _err(f"cs_weights.explicit.{name}", "needs three weights [V0, V1, V2]")
            for j, x in enumerate(w):
                if (
                    isinstance(x, bool)
                    or not isinstance(x, (int, float))
                    or not (0.0 <= x <= v["cs_w_max"])
                ):
                    raise _err(
                        f"cs_weights.explicit.{name}[{j}]",
                        f"must lie in [0, cs_w_max = {v['cs_w_max']}], got {x!r}",
                    )
            ws.append(tuple(float(x) for x in w))
        to_l, to_r = ws[0], ws[1]  # type: ignore[assignment]
    else:
        raise _err(
            "cs_weights",
            f"{cs!r} is not implemented here ('pretrained', 'naive' or {{'explicit': ...}})",
        )
    return Params(
        values,
        to_l,
        to_r,
        brain["stdp_enabled"],
        gate,
        dict(brain),
        adaptation_rule=brain["adaptation_rule"],
        inactivation=brain["inactivation"],
        exploration=brain["exploration"],
        scan_steps=ints["scan_steps"],
        scan_wander_steps=ints["scan_wander_steps"],
    )


# ---------------------------------------------------------------------------------------------
# Layout: neurons and synapses, in the Rust network's order
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# Noise: ChaCha8, as rand_chacha 0.9's ChaCha8Rng
# ---------------------------------------------------------------------------------------------

_MASK = 0xFFFFFFFF


def _rotl(x: int, n: int) -> int:
    return ((x << n) | (x >> (32 - n))) & _MASK


def _quarter(s: list[int], a: int, b: int, c: int, d: int) -> None:
    s[a] = (s[a] + s[b]) & _MASK
    s[d] = _rotl(s[d] ^ s[a], 16)
    s[c] = (s[c] + s[d]) & _MASK
    s[b] = _rotl(s[b] ^ s[c], 12)
    s[a] = (s[a] + s[b]) & _MASK
    s[d] = _rotl(s[d] ^ s[a], 8)
    s[c] = (s[c] + s[d]) & _MASK
    s[b] = _rotl(s[b] ^ s[c], 7)


class ChaCha8:
    """The word stream of `rand_chacha::ChaCha8Rng::from_seed(seed)`: ChaCha with 8 rounds, a
    64-bit block counter from 0 and stream 0; `next_u64` joins two consecutive 32-bit words,
    low word first (rand_core's `BlockRng`)."""

    def __init__(self, seed: bytes):
        if len(seed) != 32:
            raise ValueError("ChaCha8 needs a 32-byte seed")
        self.seed = seed
        self._key = list(struct.unpack("<8I", seed))
        self.block = 0
        self._words: list[int] = []
        self.word_pos = 0  # 32-bit words handed out so far

    def _refill(self) -> None:
        c = self.block
        init = [
            0x61707865,
            0x3320646E,
            0x79622D32,
            0x6B206574,
            *self._key,
            c & _MASK,
            c >> 32,
            0,
            0,
        ]
        s = list(init)
        for _ in range(4):
            _quarter(s, 0, 4, 8, 12)
            _quarter(s, 1, 5, 9, 13)
            _quarter(s, 2, 6, 10, 14)
            _quarter(s, 3, 7, 11, 15)
            _quarter(s, 0, 5, 10, 15)
            _quarter(s, 1, 6, 11, 12)
            _quarter(s, 2, 7, 8, 13)
            _quarter(s, 3, 4, 9, 14)
        self._words = [(x + y) & _MASK for x, y in zip(s, init, strict=True)]
        self.block += 1

    def next_u32(self) -> int:
        if not self._words:
            self._refill()
        self.word_pos += 1
        return self._words.pop(0)

    def next_u64(self) -> int:
        lo = self.next_u32()
        return (self.next_u32() << 32) | lo


def noise_rng(seed: int, robot: str) -> ChaCha8:
    """The RNG of a robot's exploration noise (`brain.rs::noise_rng`): keyed by the seed and
    the robot's name."""
    h = hashlib.sha256()
    h.update(b"swarmstep/brain-noise/v1")
    h.update(struct.pack("<Q", seed))
    name = robot.encode()
    h.update(struct.pack("<Q", len(name)))
    h.update(name)
    return ChaCha8(h.digest())


def uniform_pm1(rng: ChaCha8) -> float:
    """Uniform in [−1, 1) from the top 53 bits of one word, exactly as `brain.rs`."""
    x = float(rng.next_u64() >> 11) * (1.0 / float(1 << 53))
    return 2.0 * x - 1.0


# ---------------------------------------------------------------------------------------------
# Encoding, adaptation, transduction
# ---------------------------------------------------------------------------------------------


def f32(x: float) -> float:
    """`x as f32`, back as a Python float (exact)."""
    return float(np.float32(x))


def vision_current(p: Params, fill: float) -> float:
    """`brain.rs::vision_current`: `gain · (floor + (1 − floor) · f)` for a fill f > 0."""
    if fill > 0.0:
        return p.vision_gain * (p.vision_floor + (1.0 - p.vision_floor) * fill)
    return 0.0


class Adaptation:
    """Module biases `B_k` and T_aN eligibility traces (`adaptation.rs`), operation for
    operation, under each `adaptation_rule` and `inactivation`."""

    def __init__(self, p: Params, colours: int):
        self.p = p
        self.bias = [p.bias_init] * colours
        self.eligibility = [0.0] * colours

    def on_target_spike(self, k: int) -> None:
        """A spike of module k's TLC or TRC: charges T_aN_k (under `inactivation: module`
        only while the module is not inactivated, `B_k > i_ina`)."""
        if self.p.inactivation != "module" or self.bias[k] > self.p.i_ina:
            self.eligibility[k] += self.p.tan_charge

    def charged(self, k: int) -> bool:
        return self.eligibility[k] > self.p.tan_threshold

    def apply_signal(self, r: float) -> bool:
        """One signal r: each charged module adds `r·ΔV_D` to its own bias and `r·other` to
        every other one (`other` = ΔV_H under `paper`, −ΔV_D/(n − 1) under `balanced`; `none`
        changes nothing), summed in colour order, scaled by g_A, clamped; traces cleared.
        Returns whether a bias changed."""
        p, n = self.p, len(self.bias)
        if p.adaptation_rule == "none":
            self.eligibility = [0.0] * n
            return False
        if p.adaptation_rule == "balanced":
            other = -p.delta_vd / float(n - 1) if n > 1 else 0.0
        else:
            other = p.delta_vh
        delta = [0.0] * n
        anyc = False
        for j in range(n):
            if not self.charged(j):
                continue
            anyc = True
            for k in range(n):
                delta[k] += r * p.delta_vd if k == j else r * other
        changed = False
        if anyc:
            for k in range(n):
                nb = min(max(self.bias[k] + p.g_a * delta[k], p.bias_min), p.bias_max)
                changed |= struct.pack("<d", nb) != struct.pack("<d", self.bias[k])
                self.bias[k] = nb
        self.eligibility = [0.0] * n
        return changed

    def end_step(self) -> None:
        if self.p.tan_decay != 1.0:
            self.eligibility = [e * self.p.tan_decay for e in self.eligibility]


def wheel_speed(p: Params, n: int) -> float:
    """Transduction: `v_base + k · n`, clamped to ±top speed, as f32."""
    s = p.wheel_base_speed + p.wheel_gain * float(n)
    return f32(min(max(s, -p.wheel_max_speed), p.wheel_max_speed))


def rust_f64(x: float) -> str:
    """`x` as serde_json writes an f64 (ryu's shortest form: `20.0`, `0.00001`, `1e-9`,
    `1.5e16`)."""
    if x == 0.0:
        return "-0.0" if math.copysign(1.0, x) < 0 else "0.0"
    sign = "-" if x < 0 else ""
    mant, _, e = repr(abs(x)).partition("e")
    whole, _, frac = mant.partition(".")
    digits = (whole + frac).lstrip("0")
    point = len(whole) + int(e or 0) - (len(whole + frac) - len((whole + frac).lstrip("0")))
    digits = digits.rstrip("0") or "0"
    n = len(digits)
    if point - n >= 0 and point <= 16:
        return f"{sign}{digits}{'0' * (point - n)}.0"
    if 0 < point <= 16:
        return f"{sign}{digits[:point]}.{digits[point:]}"
    if -5 < point <= 0:
        return f"{sign}0.{'0' * -point}{digits}"
    tail = f".{digits[1:]}" if n > 1 else ""
    return f"{sign}{digits[0]}{tail}e{point - 1}"


def _rust_json(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return rust_f64(x)
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, list):
        return "[" + ",".join(_rust_json(y) for y in x) + "]"
    if isinstance(x, dict):
        return "{" + ",".join(f"{json.dumps(k)}:{_rust_json(v)}" for k, v in x.items()) + "}"
    raise TypeError(f"not JSON: {x!r}")


def reference_json(brain: dict[str, Any]) -> str:
    """The BrainParams JSON text exactly as the Rust brain's serde writes it (compact, fields
    in `FIELDS` order, floats in ryu's form): what its state digest hashes. The JSON numbers of
    f64 fields are written as floats (`20` given is `20.0`), of the u32 ones as integers."""
    out = []
    for k in FIELDS:
        x = brain[k]
        if k in NUMERIC_FIELDS:
            x = float(x)
        elif k == "cs_weights" and isinstance(x, dict):
            ex = x["explicit"]
            x = {"explicit": {n: [float(w) for w in ex[n]] for n in ("to_visln", "to_visrn")}}
        out.append(f"{json.dumps(k)}:{_rust_json(x)}")
    return "{" + ",".join(out) + "}"


# ---------------------------------------------------------------------------------------------
# The brain shell
# ---------------------------------------------------------------------------------------------


@dataclass
class Window:
    """What a simulator reports of one integrated window."""

    #: Spikes per internal neuron in the window.
    counts: list[int]


class SimulatorBrain(Brain, ABC):
    """One robot's brain: the protocol-facing part and everything simulator-independent. A
    subclass integrates the window (`_run_window`) and exposes its state. It is a
    `swarmstep.Brain`: `swarmstep.serve(Brian2Brain, …)` serves robots with it, the class
    being its own factory (it takes a `swarmstep.Setup` or the setup's JSON object, and a
    `swarmstep.Frame` or the frame's JSON object).

    Per frame (`step`), as `SpikingBrain::try_step`: check the frame; set every sensor
    neuron's current (contact, distance, target sensors, vision with the module's encoding);
    draw the two motor noise currents (left first); open the STDP gate of each module whose
    target sensors are touched (gate `target_sensor`) or of all (`always`); integrate the
    window; charge each T_aN once per spike of its TLC/TRC; turn the MLN/MRN spike counts into
    wheel speeds (under `exploration: scan`, a turn in place while nothing is seen or avoided);
    then apply the frame's signals in order and, if a bias changed, set it on the module's
    vision neurons; finally the optional trace decay.
    """

    #: Name of the simulator, for errors, digests and reports.
    simulator = "?"

    def __init__(self, setup: dict[str, Any] | Setup):
        if isinstance(setup, Setup):
            setup = (
                dict(setup.raw)
                if setup.raw
                else {
                    "robot": setup.robot,
                    "index": setup.index,
                    "seed": setup.seed,
                    "colours": list(setup.colours),
                    "brain": dict(setup.brain),
                    "tick": setup.tick,
                }
            )
        if not isinstance(setup, dict):
            raise BrainConfigError("setup: expected the BrainSetup object")
        for k in ("robot", "seed", "colours", "brain"):
            if k not in setup:
                raise BrainConfigError(f"setup.{k}: missing")
        robot, seed, colours = setup["robot"], setup["seed"], setup["colours"]
        if not isinstance(robot, str) or not robot:
            raise BrainConfigError("setup.robot: must be a non-empty string")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 1 << 64:
            raise BrainConfigError(f"setup.seed: must be an integer in [0, 2^64), got {seed!r}")
        if not isinstance(colours, list) or not colours:
            raise BrainConfigError("setup.colours: must be a non-empty list of names")
        for i, c in enumerate(colours):
            if not isinstance(c, str) or not c or c in colours[:i]:
                raise BrainConfigError(f"setup.colours: {c!r} is empty or repeated")
        self.setup = setup
        self.robot: str = robot
        self.seed: int = seed
        self.colours: list[str] = list(colours)
        self.p = parse_params(setup["brain"])
        self.layout = Layout(self.p, self.colours)
        self.adapt = Adaptation(self.p, len(self.colours))
        self.rng = noise_rng(seed, robot)
        self.noise = [0.0, 0.0]
        self.tick: int | None = None
        self.wheels = [0.0, 0.0]
        self.scan_phase = 0
        self.rejected = 0
        self.counts = [0] * self.layout.n
        self.totals = [0] * self.layout.n
        self._last: tuple[Any, tuple[float, float]] | None = None
        self._build()

    # --- what a simulator provides -----------------------------------------------------------

    @abstractmethod
    def _build(self) -> None:
        """Create the network: `self.layout`'s neurons at their resting points, its synapses."""

    @abstractmethod
    def _run_window(self, ext: list[float], learn: list[bool]) -> list[int]:
        """Integrate one window with `ext` (per internal neuron) as constant external current
        and the STDP gate `learn` (per internal neuron, as presynaptic side); return the spike
        count of every internal neuron."""

    @abstractmethod
    def _set_bias(self, neuron: int, bias: float) -> None:
        """Set the bias current of internal neuron `neuron`."""

    @abstractmethod
    def _state_arrays(self) -> dict[str, np.ndarray]:
        """Every state variable that determines the future, as float64 arrays (hashed)."""

    @abstractmethod
    def _neuron_state(self) -> dict[str, list[float]]:
        """Per internal neuron: `v`, `u`, `bias`, `input` (the total input current, sensor +
        synaptic, of the last Euler step)."""

    @abstractmethod
    def _weights(self) -> list[float]:
        """Current weight of every synapse of `self.layout.synapses`, in that order."""

    @abstractmethod
    def _last_window_detail(self, trace_of: int | None) -> tuple[list[list[int]], list[float]]:
        """Spike steps (0-based Euler step within the last window) of every internal neuron,
        and, if `trace_of` is given, that neuron's membrane trace over the last window (one
        sample per `trace_dt_ms`: `v` at the end of the interval, or `v_peak` if it spiked
        in it)."""

    # --- the protocol's brain interface ------------------------------------------------------

    def check(self, f: dict[str, Any]) -> None:
        """Raise `FrameRejected` if the frame does not fit (as `SpikingBrain::check`)."""
        if not isinstance(f, dict):
            raise FrameRejected("frame: expected a SensorFrame object")
        if f.get("robot") != self.robot:
            raise FrameRejected(
                f"frame is for robot {f.get('robot')!r}, this brain is {self.robot!r}"
            )
        cols = f.get("colours")
        names = [c.get("colour") if isinstance(c, dict) else None for c in cols or []]
        if names != self.colours:
            raise FrameRejected(
                f"frame colours {names} do not match the brain's modules "
                f"{self.colours} (names and order)"
            )
        tick = f.get("tick")
        if isinstance(tick, bool) or not isinstance(tick, int) or tick < 0:
            raise FrameRejected(f"frame tick {tick!r} is not a tick")
        if self.tick is not None and tick <= self.tick:
            raise FrameRejected(
                f"frame tick {tick} is not after the last processed tick {self.tick}"
            )

        def pair(name: str, kind: type, value: Any) -> None:
            if (
                not isinstance(value, list)
                or len(value) != 2
                or not all(
                    isinstance(x, kind) and (kind is bool or not isinstance(x, bool)) for x in value
                )
            ):
                raise FrameRejected(f"frame field {name} must be two {kind.__name__}s")

        def unit(name: str, x: Any) -> None:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= x <= 1.0:
                raise FrameRejected(f"frame field {name} = {x!r} is outside [0, 1]")

        pair("contact", bool, f.get("contact"))
        d = f.get("distance")
        if not isinstance(d, list) or len(d) != 2:
            raise FrameRejected("frame field distance must be two numbers")
        for i, x in enumerate(d):
            unit(f"distance[{i}]", x)
        for k, c in enumerate(cols or []):
            vis = c.get("vision")
            if not isinstance(vis, list) or len(vis) != 3:
                raise FrameRejected(f"frame field colours[{k}].vision must be three numbers")
            for j, x in enumerate(vis):
                unit(f"colours[{k}].vision[{j}]", x)
            pair(f"colours[{k}].touch", bool, c.get("touch"))
        sig = f.get("signals", [])
        if not isinstance(sig, list):
            raise FrameRejected("frame field signals must be a list")
        for i, r in enumerate(sig):
            if isinstance(r, bool) or not isinstance(r, (int, float)) or not -1.0 <= r <= 1.0:
                raise FrameRejected(f"frame field signals[{i}] = {r!r} is outside [-1, 1]")

    def step(self, frame: dict[str, Any] | Frame) -> tuple[float, float]:
        """Process one SensorFrame (a `swarmstep.Frame` or its JSON object) and return the
        wheel speeds (m/s). The same frame again (a resend) gets the same answer without
        stepping. Raises `FrameRejected` (state untouched, counted in `rejected`) for a frame
        that does not fit."""
        if isinstance(frame, Frame):
            frame = frame.raw
        model = (
            {k: v for k, v in frame.items() if k not in ("protocol_version", "epoch")}
            if isinstance(frame, dict)
            else frame
        )
        if self._last is not None and self._last[0] == model:
            return self._last[1]
        try:
            self.check(model)
        except FrameRejected:
            self.rejected += 1
            raise
        out = self._step(model)
        self._last = (model, out)
        return out

    def _step(self, f: dict[str, Any]) -> tuple[float, float]:
        p, lay = self.p, self.layout
        # Frame values are f32 in the protocol: the Rust brain widens the f32 it parsed.
        ext = [0.0] * lay.n
        ext[CL] = p.contact_current if f["contact"][0] else 0.0
        ext[CR] = p.contact_current if f["contact"][1] else 0.0
        ext[DL] = p.distance_gain * f32(f["distance"][0])
        ext[DR] = p.distance_gain * f32(f["distance"][1])
        learn = [True] * lay.n
        for k, s in enumerate(f["colours"]):
            ext[module_neuron(k, TLC)] = p.touch_current if s["touch"][0] else 0.0
            ext[module_neuron(k, TRC)] = p.touch_current if s["touch"][1] else 0.0
            for j in range(3):
                ext[module_neuron(k, V0 + j)] = vision_current(p, f32(s["vision"][j]))
            gate = p.stdp_gate == "always" or bool(s["touch"][0] or s["touch"][1])
            for j in range(3):
                learn[module_neuron(k, V0 + j)] = gate
        self.noise = [
            p.motor_noise * uniform_pm1(self.rng),
            p.motor_noise * uniform_pm1(self.rng),
        ]
        ext[lay.mln] = self.noise[0]
        ext[lay.mrn] = self.noise[1]

        counts = self._run_window(ext, learn)
        self.counts = list(counts)
        self.totals = [t + c for t, c in zip(self.totals, counts, strict=True)]
        for k in range(len(self.colours)):
            for _ in range(counts[module_neuron(k, TLC)] + counts[module_neuron(k, TRC)]):
                self.adapt.on_target_spike(k)
        self.wheels = [wheel_speed(p, counts[lay.mln]), wheel_speed(p, counts[lay.mrn])]
        if p.exploration == "scan":
            # "In view" is what this brain sees: a vision neuron fired. Avoidance keeps its
            # priority over the scan (as `SpikingBrain::try_step`).
            seen = any(counts[i] > 0 for row in lay.vision for i in row)
            avoiding = any(counts[i] > 0 for i in (CL, CR, DL, DR))
            if seen or avoiding:
                self.scan_phase = 0
            else:
                if self.scan_phase < p.scan_steps:
                    speed = f32(p.scan_speed)
                    self.wheels = [-speed, speed]
                period = min(p.scan_steps + p.scan_wander_steps, (1 << 32) - 1)
                self.scan_phase = (self.scan_phase + 1) % period
        changed = False
        for r in f.get("signals", []):
            changed |= self.adapt.apply_signal(f32(r))
        if changed:
            for k, b in enumerate(self.adapt.bias):
                for i in lay.vision[k]:
                    self._set_bias(i, b)
        self.adapt.end_step()
        self.tick = f["tick"]
        return self.wheels[0], self.wheels[1]

    def biases(self) -> list[float]:
        """Module biases `B_k` in colour order."""
        return list(self.adapt.bias)

    def digest(self) -> str:
        """SHA-256 (64 hex digits) over what determines this brain's future: the simulator's
        name, the setup (robot, seed, colours, BrainParams as canonical JSON), the last tick,
        every state variable of the network (`_state_arrays`: membrane, recovery, synaptic
        currents, STDP traces, biases, external currents, every synapse weight, as float64
        bits), the spike counts of the last window and in total, the module biases and T_aN
        traces, the noise stream's position and last draws, the last wheel speeds and the
        number of rejected frames. Two brains of the same simulator with equal digests step
        identically from here on."""
        h = hashlib.sha256()

        def put(b: bytes) -> None:
            h.update(struct.pack("<Q", len(b)))
            h.update(b)

        put(f"swarmstep-brains/{self.simulator}/v1".encode())
        put(json.dumps(self.p.raw, sort_keys=True, separators=(",", ":")).encode())
        put(self.robot.encode())
        put(struct.pack("<Q", self.seed))
        put(json.dumps(self.colours).encode())
        put(struct.pack("<?Q", self.tick is not None, self.tick or 0))
        for name, arr in sorted(self._state_arrays().items()):
            put(name.encode())
            put(np.ascontiguousarray(arr, dtype="<f8").tobytes())
        put(np.asarray(self.counts, dtype="<u8").tobytes())
        put(np.asarray(self.totals, dtype="<u8").tobytes())
        put(np.asarray(self.adapt.bias + self.adapt.eligibility, dtype="<f8").tobytes())
        put(self.rng.seed)
        put(struct.pack("<Q", self.rng.word_pos))
        put(np.asarray(self.noise, dtype="<f8").tobytes())
        put(np.asarray(self.wheels, dtype="<f4").tobytes())
        put(struct.pack("<QQ", self.scan_phase, self.rejected))
        return h.hexdigest()

    def reference_digest(self) -> str:
        """The Rust brain's digest (`SpikingBrain::hash_state`) of this brain's state: the
        same fields in the same order and encoding — the BrainParams as serde writes them,
        the nine per-neuron columns (`v`, `u`, bias, external, excitatory and inhibitory
        synaptic current, input, pre- and postsynaptic trace), the weights, spike counts,
        biases and T_aN traces, the noise stream's seed, stream and position, the noise and
        wheels, the scan phase and the rejected frames. A brain whose state is the Rust
        brain's bit for bit has its digest, so a session it drives has the `state_hash` of the
        same run with the Rust brain in the server. Needs `_reference_columns`."""
        cols = self._reference_columns()
        h = hashlib.sha256()

        def put(b: bytes) -> None:
            h.update(struct.pack("<Q", len(b)))
            h.update(b)

        def f64s(xs: Any) -> bytes:
            return np.ascontiguousarray(xs, dtype="<f8").tobytes()

        put(b"swarmstep-sdk/SpikingBrain/v1")
        put(reference_json(self.p.raw).encode())
        put(self.robot.encode())
        h.update(struct.pack("<Q", len(self.colours)))
        for c in self.colours:
            put(c.encode())
        h.update(struct.pack("<?Q", self.tick is not None, self.tick or 0))
        for xs in cols:
            h.update(struct.pack("<Q", len(xs)))
            h.update(f64s(xs))
        w = self._weights()
        h.update(struct.pack("<Q", len(w)))
        h.update(f64s(w))
        h.update(np.asarray(self.counts, dtype="<u8").tobytes())
        h.update(np.asarray(self.totals, dtype="<u8").tobytes())
        h.update(f64s(self.adapt.bias))
        h.update(f64s(self.adapt.eligibility))
        put(self.rng.seed)
        pos = self.rng.word_pos
        h.update(struct.pack("<QQQ", 0, pos & (1 << 64) - 1, pos >> 64))
        h.update(f64s(self.noise))
        h.update(np.asarray(self.wheels, dtype="<f4").tobytes())
        h.update(struct.pack("<QQ", self.scan_phase, self.rejected))
        return h.hexdigest()

    def _reference_columns(self) -> list[np.ndarray]:
        """The Rust network's nine state columns in its order (see `reference_digest`), for a
        simulator whose state has them."""
        raise NotImplementedError(
            f"{self.simulator}: its state is not the Rust brain's, no reference digest"
        )

    def snapshot(self, trace: str | None = None) -> dict[str, Any]:
        """The protocol's BrainSnapshot: every neuron (the T_aN as its trace in `v`) and every
        synapse, in the reference brain's order and form; `trace` names a neuron whose membrane
        trace over the last window is included."""
        lay, p = self.layout, self.p
        state = self._neuron_state()
        want = None
        for n in lay.snapshot_neurons:
            if n.name == trace and n.net is not None:
                want = n.net
        ran = self.tick is not None
        steps, tr = self._last_window_detail(want) if ran else ([[] for _ in range(lay.n)], [])
        neurons: list[dict[str, Any]] = []
        for n in lay.snapshot_neurons:
            if n.net is None:
                assert n.tan is not None
                neurons.append(
                    {
                        "name": n.name,
                        "role": n.role,
                        "module": n.module,
                        "v": self.adapt.eligibility[n.tan],
                        "u": 0.0,
                        "bias": 0.0,
                        "input": 0.0,
                        "spikes_last_step": 0,
                        "spikes_total": 0,
                        "spike_times_ms": [],
                    }
                )
                continue
            i = n.net
            entry: dict[str, Any] = {
                "name": n.name,
                "role": n.role,
                "module": n.module,
                "v": state["v"][i],
                "u": state["u"][i],
                "bias": state["bias"][i],
                "input": state["input"][i],
                "spikes_last_step": self.counts[i],
                "spikes_total": self.totals[i],
                "spike_times_ms": [f32((s + 1) * p.dt_ms) for s in steps[i]],
            }
            if ran and want == i:
                entry["trace"] = tr
                entry["trace_dt_ms"] = f32(p.trace_dt_ms)
            neurons.append(entry)
        w = self._weights()
        return {
            "tick": self.tick,
            "colours": list(self.colours),
            "bias": self.biases(),
            "neurons": neurons,
            "synapses": [
                {
                    "pre": lay.names[s.pre],
                    "post": lay.names[s.post],
                    "weight": w[e],
                    "plastic": s.plastic,
                }
                for e, s in enumerate(lay.synapses)
            ],
        }

    def spike_counts(self) -> list[int]:
        """Spikes of the last window per neuron in snapshot order (T_aN: 0), as the replay
        compares them."""
        return [0 if n.net is None else self.counts[n.net] for n in self.layout.snapshot_neurons]
