"""The simulator-independent brain (client-sdk/src/brain.rs's `SpikingBrain`), shared by the
Brian2 and the NEST brain: the protocol-facing shell (`check`, `step`, `biases`, `digest`,
`reference_digest`, `snapshot`) and the order of a robot step — the sensor encoding
(`vision_current`), the motor noise, the STDP gate, the window (the simulator's), the T_aN
charge, the transduction of spike counts into wheel speeds (`wheel_speed`, the scan), then the
frame's signals.

Invariant: everything here reproduces the Rust reference brain bit for bit — the same
floating-point operations in the same order, the same ChaCha8 noise words. Only the
integration of the network's window is the simulator's (`SimulatorBrain`'s abstract methods),
so whatever differs between the brains comes from there.
"""

from __future__ import annotations

import hashlib
import json
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..brain import Brain
from ..protocol import Frame, Setup
from .adaptation import Adaptation
from .network import CL, CR, DL, DR, TLC, TRC, V0, Layout, module_neuron
from .noise import noise_rng, uniform_pm1
from .params import BrainConfigError, Params, parse_params, reference_json, unhandled


class FrameRejected(ValueError):
    """A frame that does not fit this brain (other robot, other colours, stale tick, a value
    out of range). The brain's state is untouched; the caller refuses the frame."""


def f32(x: float) -> float:
    """`x as f32`, back as a Python float (exact)."""
    return float(np.float32(x))


def vision_current(p: Params, fill: float) -> float:
    """`brain.rs::vision_current`: `gain · (floor + (1 − floor) · f)` for a fill f > 0."""
    if fill > 0.0:
        return p.vision_gain * (p.vision_floor + (1.0 - p.vision_floor) * fill)
    return 0.0


def wheel_speed(p: Params, n: int) -> float:
    """Transduction: `v_base + k · n`, clamped to ±top speed, as f32."""
    s = p.wheel_base_speed + p.wheel_gain * float(n)
    return f32(min(max(s, -p.wheel_max_speed), p.wheel_max_speed))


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
            if p.stdp_gate == "always":
                gate = True
            elif p.stdp_gate == "target_sensor":
                gate = bool(s["touch"][0] or s["touch"][1])
            else:
                unhandled(p.stdp_gate)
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
        elif p.exploration != "wander":
            unhandled(p.exploration)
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
