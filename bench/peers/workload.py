"""The workload of swarmstep's neuron-update figure, for the Brian2 and NEST scripts.

`swarmstep bench` steps `n` copies of the paper brain (`swarmstep_sdk::bench::paper_brains`)
with one fixed sensor frame (`bench::sample_frame`), one core. `peer_workload.json` (written by
`cargo run --release -p swarmstep-sdk --example peer_workload`) holds that brain's parameters,
the frame, a snapshot of a fresh brain (every neuron's bias and resting state, every synapse
and its weight) and per-neuron spike counts of its first robot steps. This module turns it into
flat arrays for `n` brains, so that both peers build exactly the network swarmstep steps.

The sensor encoding below is `SpikingBrain::try_step`'s (client-sdk/src/brain.rs): the frame
fixes each neuron's input current for one robot step (300 ms = 1200 Euler steps of 0.25 ms).
"""

import json
import time
from dataclasses import dataclass

import numpy as np


@dataclass
class Brains:
    """`n` copies of the paper brain, neuron `k` of brain `b` at index `b * per_brain + k`."""

    n: int
    per_brain: int
    names: list  # per-brain neuron names, in order
    bias: np.ndarray  # (n * per_brain,)
    ext: np.ndarray  # sensor input of the frame, motor noise excluded
    v0: np.ndarray
    u0: np.ndarray
    pre: np.ndarray  # synapses, indices into the flat neuron arrays
    post: np.ndarray
    w: np.ndarray
    motor: np.ndarray  # flat indices of MLN, MRN of every brain, shape (n, 2)
    params: dict
    check: dict

    @property
    def neurons(self):
        return self.n * self.per_brain

    @property
    def steps_per_robot_step(self):
        p = self.params
        return int(round(p["window_ms"] / p["dt_ms"]))

    def noise(self, rng):
        """One exploration-noise sample per motor neuron, as each robot step draws it."""
        a = self.params["motor_noise"]
        return rng.uniform(-a, a, size=self.motor.shape)

    def inputs(self, rng=None):
        """Input currents of one robot step (`ext`, with fresh motor noise when `rng` is given)."""
        ext = self.ext.copy()
        if rng is not None:
            ext[self.motor.ravel()] = self.noise(rng).ravel()
        return ext


def f32(x):
    """The frame's values are f32; the brain widens them to f64 (`f64::from`)."""
    return float(np.float32(x))


def encode(params, frame, names):
    """Per-neuron input currents of `frame` (`SpikingBrain::try_step`), motor noise zero."""
    p = params
    ext = dict.fromkeys(names, 0.0)
    ext["CL"] = p["contact_current"] if frame["contact"][0] else 0.0
    ext["CR"] = p["contact_current"] if frame["contact"][1] else 0.0
    ext["DL"] = p["distance_gain"] * f32(frame["distance"][0])
    ext["DR"] = p["distance_gain"] * f32(frame["distance"][1])
    for s in frame["colours"]:
        c = s["colour"]
        ext[f"TLC_{c}"] = p["touch_current"] if s["touch"][0] else 0.0
        ext[f"TRC_{c}"] = p["touch_current"] if s["touch"][1] else 0.0
        for j in range(3):
            f = f32(s["vision"][j])
            ext[f"V{j}_{c}"] = (
                p["vision_gain"] * (p["vision_floor"] + (1.0 - p["vision_floor"]) * f)
                if f > 0.0
                else 0.0
            )
    return np.array([ext[n] for n in names])


def load(path, n):
    with open(path) as fh:
        wl = json.load(fh)
    params, frame, snap = wl["params"], wl["frame"], wl["brain"]
    # T_aN ("adaptation") are latches, not Izhikevich neurons: swarmstep does not integrate
    # them and does not count them (28 integrated neurons of the 32 for 4 colours).
    neurons = [x for x in snap["neurons"] if x["role"] != "adaptation"]
    names = [x["name"] for x in neurons]
    k = len(names)
    assert k * int(round(params["window_ms"] / params["dt_ms"])) == wl["neuron_updates_per_step"]
    index = {name: i for i, name in enumerate(names)}
    pre1 = np.array([index[s["pre"]] for s in snap["synapses"]])
    post1 = np.array([index[s["post"]] for s in snap["synapses"]])
    w1 = np.array([s["weight"] for s in snap["synapses"]])
    offs = (np.arange(n) * k)[:, None]
    return Brains(
        n=n,
        per_brain=k,
        names=names,
        bias=np.tile([x["bias"] for x in neurons], n).astype(float),
        ext=np.tile(encode(params, frame, names), n),
        v0=np.tile([x["v"] for x in neurons], n).astype(float),
        u0=np.tile([x["u"] for x in neurons], n).astype(float),
        pre=(pre1[None, :] + offs).ravel(),
        post=(post1[None, :] + offs).ravel(),
        w=np.tile(w1, n),
        motor=np.array([[index["MLN"], index["MRN"]]]) + offs,
        params=params,
        check=wl["check"],
    )


# Isolated neurons, spikes in 300 ms from the resting point of the bias: MODEL.md §2's
# reference figures (client-sdk/src/neuron.rs, `reference_spike_counts`).
REFERENCE = [
    (20.0, 8.0, 8),
    (22.0, 8.0, 10),
    (20.0, 3.0, 2),
    (18.0, 6.0, 3),
    (14.0, 8.5, 0),
    (14.0, 10.0, 3),
    (22.0, 0.0, 0),
    (20.0, 0.0, 0),
]


def resting_state(params, i):
    """`Izhikevich::resting_state`: the stable fixed point for constant current `i`."""
    k = 5.0 - params["izh_b"]
    disc = k * k - 0.16 * (140.0 + i)
    v = (-k - np.sqrt(disc)) / 0.08 if disc >= 0 else params["izh_c"]
    return v, params["izh_b"] * v


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0
