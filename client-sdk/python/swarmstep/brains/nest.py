"""The paper's robot brain integrated by NEST (3.10, its built-in `izhikevich` model), as a
remote brain.

    python -m swarmstep.brains.nest --connect tcp/127.0.0.1:7447 --session s1 \
        --robots r1,r2 --key KEY

# How MODEL.md's network is mapped onto NEST's own models (measured in docs/REPLICATION.md)

**The neuron.** NEST's `izhikevich` has the printed equation (0.04v² + 5v + 140 − u + I), the
threshold (`V_th` = v_peak, checked after the update), the reset (`c`, `d`) and a floor
(`V_min` = v_floor); the bias and the robot step's sensor current are its `I_e`. Its default
integration, `consistent_integration = True`, is forward Euler with u updated from the *old*
v. That is why NEST missed MODEL.md's first reference count (bias 20, input 8: 7 spikes in
300 ms, not 8): in the reference scheme (u from the *new* v) the 8th spike falls on the
window's very last Euler step (step 1199 of 1200), and NEST's scheme fires a little later —
7, 12 and 9 Euler steps late on the 4th, 6th and 8th spike. A parameter mapping does not remove
it: with v' = V − β, U = (1 − h·a)·u_prev + b'·β, b' = (1 − h·a)·b, β = h·a·b / 0.08 (and the
constant terms moved into `I_e`) the old-v scheme equals the new-v scheme between spikes
exactly, but at a reset NEST's next u sees the reset potential where the reference sees the
pre-reset one (30…120 mV); the remaining per-spike error (≈ 0.0005·(v_pre − v̄) in u) still
moves that 8th spike out of the window. NEST's other option, `consistent_integration =
False`, is the scheme of Izhikevich (2003): v in two half steps of h/2, then u from the new v.
It passes every reference count of MODEL.md §2 (a pytest checks them through NEST), spiking on
average about one Euler step earlier than the reference scheme per inter-spike interval of
~185 steps. This brain uses it, with resolution = dt_ms.

**The synapses.** NEST's `izhikevich` has no current-based exponential synapses: a spike's
weight enters as `I_syn` of one time step (with `consistent_integration = False` it is a
current, added in both half steps). The brain builds each synapse of weight w and time constant
τ (5 ms excitatory, 20 ms inhibitory) as a bundle of NEST `static_synapse` connections between
the same two neurons with delays (k + 1)·h and weights w·f^k, f = exp(−h/τ), k = 0 … K − 1:
the step-by-step current of an exponential synapse, delivered by NEST's own event queue, exact
until the tail, cut where what it leaves out is below 1e-9·w (K = 475 at 5 ms, 2009 at 20 ms).
A spike at step s then drives its target from step s + 1 on with w, w·f, w·f², … — the
reference brain's one-step delay and decay. Zero-weight static synapses are not built.

**STDP.** The plastic CS synapses learn in trace form, in the reference brain's order
(depression at the presynaptic spike after the weight was delivered, potentiation at the
postsynaptic spike, traces bumped after both, gated per presynaptic neuron and window). NEST's
`stdp_synapse` cannot stand in for it: it updates lazily at the next presynaptic spike, with the
dendritic delay in its timing, and a bundle's K delays would each pair differently. So in a
window in which some module's gate is open (and STDP is on), NEST is advanced one Euler step at
a time (`nest.Run(h)` inside one `RunManager`) and after each step the rule updates the
weights and re-sets the affected bundles; every other window is one `nest.Simulate`. The traces
and the synaptic currents the inspector shows are computed from NEST's recorded spike times.

**One NEST kernel per brain.** NEST has one kernel per process and `Simulate` advances every
node in it, so each robot's network lives in a worker process of its own
(`python -m swarmstep.brains.nest --worker`, spoken to over pipes); the brain shell
(`simulator.SimulatorBrain`) stays in the caller's process.
"""

from __future__ import annotations

import contextlib
import math
import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

from ..errors import MissingExtra, SimulatorError

try:
    import numpy as np
except ImportError as e:  # without the [nest] extra
    raise MissingExtra("swarmstep.brains.nest", "nest", e.name or "numpy") from e

from .network import Layout, decay_factor, resting_state
from .params import Params, parse_params
from .simulator import SimulatorBrain

#: Version this module was written and measured against (pyproject pins the same).
NEST_VERSION = "3.10.0"
#: A synapse bundle stops where the current it leaves out is below this share of its weight.
TAIL = 1e-9


def bundle_length(f: float) -> int:
    """Connections of a bundle for per-step decay f: the smallest K with f^K/(1 − f) < TAIL."""
    return max(1, math.ceil(math.log(TAIL * (1.0 - f)) / math.log(f)))


def neuron_params(p: Params) -> dict[str, Any]:
    return {
        "a": p.izh_a,
        "b": p.izh_b,
        "c": p.izh_c,
        "d": p.izh_d,
        "V_th": p.v_peak,
        "V_min": p.v_floor,
        "consistent_integration": False,
    }


def _import_nest() -> Any:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("PYNEST_QUIET", "1")
    try:
        import nest
    except ImportError as e:  # without the [nest] extra
        raise MissingExtra("swarmstep.brains.nest", "nest", e.name or "nest") from e

    return nest


def _reset(nest: Any, dt_ms: float) -> None:
    nest.ResetKernel()
    nest.verbosity = nest.VerbosityLevel.ERROR
    nest.set(resolution=dt_ms, local_num_threads=1, print_time=False)


def reference_counts(p: Params, cases: list[tuple[float, float]], ms: float = 300.0) -> list[int]:
    """Spikes in `ms` of isolated NEST `izhikevich` neurons, as this brain configures them,
    each from its bias's resting point with constant input: MODEL.md §2's protocol. Resets the
    NEST kernel of this process."""
    nest = _import_nest()
    _reset(nest, p.dt_ms)
    pop = nest.Create("izhikevich", len(cases), params=neuron_params(p))
    rest = [resting_state(p, b) for b, _ in cases]
    pop.set(
        V_m=[r[0] for r in rest],
        U_m=[r[1] for r in rest],
        I_e=[b + i for b, i in cases],
    )
    sr = nest.Create("spike_recorder")
    nest.Connect(pop, sr)
    nest.Simulate(ms)
    senders = np.asarray(sr.get("events")["senders"], dtype=np.int64)
    return [int(x) for x in np.bincount(senders - pop[0].global_id, minlength=len(cases))]


class NestNetwork:
    """The network of one robot in this process's NEST kernel (see the module doc)."""

    def __init__(self, brain: dict[str, Any], colours: list[str]):
        self.nest = nest = _import_nest()
        self.p = p = parse_params(brain)
        self.lay = lay = Layout(p, colours)
        h = p.dt_ms
        self.h = h
        self.steps = p.steps_per_window
        _reset(nest, h)
        n = lay.n
        self.pop = nest.Create("izhikevich", n, params=neuron_params(p))
        rest = [resting_state(p, x) for x in lay.bias]
        self.pop.set(V_m=[r[0] for r in rest], U_m=[r[1] for r in rest], I_e=list(lay.bias))
        self.ids = np.array(self.pop.tolist())
        self.bias = list(lay.bias)
        self.ext = [0.0] * n
        self.fe = decay_factor(h, p.tau_syn_ms)
        self.fi = decay_factor(h, p.tau_syn_inh_ms)
        self.fp = decay_factor(h, p.stdp_tau_plus_ms)
        self.fm = decay_factor(h, p.stdp_tau_minus_ms)
        self.w = [s.weight for s in lay.synapses]
        self.bundles: dict[int, Any] = {}
        kernel = getattr(nest, "nestkernel_api", None) or sys.modules.get("nest.nestkernel_api")
        self._set_status = getattr(kernel, "llapi_set_connection_status", None)
        self._set_nodes = getattr(kernel, "llapi_set_nc_status", None)
        self._profiles: dict[float, np.ndarray] = {}
        pre, post, wts, dls = [], [], [], []
        for s in lay.synapses:
            if s.weight == 0.0 and not s.plastic:
                continue
            prof = self._profile(s.weight)
            k = len(prof)
            pre.append(np.full(k, self.ids[s.pre]))
            post.append(np.full(k, self.ids[s.post]))
            wts.append(s.weight * prof)
            dls.append(h * np.arange(1, k + 1))
        nest.Connect(
            np.concatenate(pre),
            np.concatenate(post),
            "one_to_one",
            {
                "synapse_model": "static_synapse",
                "weight": np.concatenate(wts),
                "delay": np.concatenate(dls),
            },
        )
        for e, s in enumerate(lay.synapses):
            if s.plastic:
                conns = nest.GetConnections(self.pop[s.pre], self.pop[s.post])
                order = np.rint(np.asarray(conns.get("delay"), dtype=float) / h).astype(int) - 1
                self.bundles[e] = (conns, order)
        self.sr = nest.Create("spike_recorder")
        nest.Connect(self.pop, self.sr)
        self.mm = nest.Create("multimeter", params={"record_from": ["V_m"], "interval": h})
        nest.Connect(self.mm, self.pop)
        self.plastic_out: list[list[int]] = [[] for _ in range(n)]
        self.plastic_in: list[list[int]] = [[] for _ in range(n)]
        for e, s in enumerate(lay.synapses):
            if s.plastic:
                self.plastic_out[s.pre].append(e)
                self.plastic_in[s.post].append(e)
        # Reference-brain bookkeeping from the recorded spikes (see `_account`).
        self.x_pre = np.zeros(n)
        self.x_post = np.zeros(n)
        self.ie = np.zeros(n)
        self.ii = np.zeros(n)
        self.inp = np.zeros(n)
        # Euler steps NEST had advanced when the current (or last) window began: a spike at
        # time t fell on the window's step round(t / h) − t0 − 1. Counted here, not read from
        # `nest.biological_time`: reading any kernel attribute fetches the whole kernel status,
        # whose `spike_buffer_resize_log` NEST 3.10 grows by one entry per communication step
        # (here every Euler step), so each read costs ~0.25 ms more per window already run
        # (0.12 s a window after 450 windows).
        self.t0 = 0
        self.clock = 0
        self.last_steps: list[list[int]] = [[] for _ in range(n)]

    def _profile(self, w: float) -> np.ndarray:
        """f^k for k < K: the decay of one spike's current, step by step as the reference
        brain multiplies it."""
        f = self.fe if w >= 0.0 else self.fi
        if f not in self._profiles:
            k = bundle_length(f)
            prof = np.empty(k)
            x = 1.0
            for j in range(k):
                prof[j] = x
                x *= f
            self._profiles[f] = prof
        return self._profiles[f]

    def set_bias(self, neuron: int, bias: float) -> None:
        self.bias[neuron] = bias

    def _set_weight(self, e: int) -> None:
        conns, order = self.bundles[e]
        ws = (self.w[e] * self._profile(self.w[e])[order]).tolist()
        # `SynapseCollection.set` costs ~10 ms a call in checks (kernel status, MPI size);
        # the kernel call it ends in takes a list of per-connection dicts and ~0.3 ms.
        if self._set_status is not None:
            self._set_status(conns._datum, [{"weight": w} for w in ws])
        else:
            conns.set(weight=ws)

    def _read_spikes(self, since: int = 0) -> tuple[np.ndarray, np.ndarray]:
        ev = self.sr.get("events")
        senders = np.asarray(ev["senders"], dtype=np.int64)[since:] - int(self.ids[0])
        steps = np.rint(np.asarray(ev["times"], dtype=float)[since:] / self.h).astype(np.int64)
        return senders, steps - self.t0 - 1

    def _set(self, nodes: Any, params: list[dict[str, Any]]) -> None:
        """Set per-node parameters by the kernel call `NodeCollection.set` ends in: the
        high-level call first fetches the first node's whole status (for the multimeter, every
        sample it holds) to decide how to spread the values, ~5 ms a call."""
        if self._set_nodes is not None:
            self._set_nodes(nodes._datum, params)
        else:
            nodes.set(params if len(params) > 1 else params[0])

    def run_window(self, ext: list[float], learn: list[bool]) -> list[int]:
        nest, p, lay, n = self.nest, self.p, self.lay, self.lay.n
        self.ext = list(ext)
        self._set(self.pop, [{"I_e": b + x} for b, x in zip(self.bias, ext, strict=True)])
        self._set(self.sr, [{"n_events": 0}])
        self._set(self.mm, [{"n_events": 0}])
        self.t0 = self.clock
        learning = p.stdp_enabled and any(learn[s.pre] for s in lay.synapses if s.plastic)
        counts = [0] * n
        steps: list[list[int]] = [[] for _ in range(n)]
        if not learning:
            nest.Simulate(self.steps * self.h)
            senders, at = self._read_spikes()
            for i, s in sorted(
                zip(senders.tolist(), at.tolist(), strict=True), key=lambda x: (x[1], x[0])
            ):
                steps[i].append(s)
            self._account(steps)
        else:
            seen = 0
            self._account_start()
            with nest.RunManager():
                for s in range(self.steps):
                    nest.Run(self.h)
                    fired: list[int] = []
                    if int(self.sr.n_events) > seen:
                        senders, _ = self._read_spikes(seen)
                        seen += len(senders)
                        fired = sorted(int(x) for x in senders)
                    for i in fired:
                        steps[i].append(s)
                    self._stdp_step(fired, learn)
            self._account_end(steps)
        self.clock += self.steps
        for i in range(n):
            counts[i] = len(steps[i])
        self.last_steps = steps
        return counts

    # --- the reference brain's bookkeeping: STDP traces and synaptic currents ---------------

    def _account_start(self) -> None:
        self._step_ie = self.ie.copy()
        self._step_ii = self.ii.copy()

    def _deliver(self, i: int, ie: np.ndarray, ii: np.ndarray) -> None:
        for e, syn in enumerate(self.lay.synapses):
            if syn.pre == i:
                if self.w[e] >= 0.0:
                    ie[syn.post] += self.w[e]
                else:
                    ii[syn.post] += self.w[e]

    def _stdp_step(self, fired: list[int], learn: list[bool]) -> None:
        """One Euler step of the reference brain's trace STDP (`Network::deliver`), after NEST
        has integrated it: decay, then per fired neuron in index order delivery, depression of
        its plastic outputs, potentiation of its plastic inputs; then the bumps."""
        p = self.p
        self.inp = np.asarray(self.ext) + self._step_ie + self._step_ii
        self._step_ie *= self.fe
        self._step_ii *= self.fi
        self.x_pre *= self.fp
        self.x_post *= self.fm
        changed: set[int] = set()
        syn = self.lay.synapses
        for i in fired:
            self._deliver(i, self._step_ie, self._step_ii)
            if learn[i]:
                for e in self.plastic_out[i]:
                    self.w[e] = max(self.w[e] - p.stdp_a_minus * self.x_post[syn[e].post], 0.0)
                    changed.add(e)
            for e in self.plastic_in[i]:
                if learn[syn[e].pre]:
                    self.w[e] = min(self.w[e] + p.stdp_a_plus * self.x_pre[syn[e].pre], p.cs_w_max)
                    changed.add(e)
        for i in fired:
            self.x_pre[i] += 1.0
            self.x_post[i] += 1.0
        for e in changed:
            self._set_weight(e)

    def _account_end(self, steps: list[list[int]]) -> None:
        self.ie, self.ii = self._step_ie, self._step_ii

    def _account(self, steps: list[list[int]]) -> None:
        """Advance the traces and currents over a window with fixed weights, from the spike
        steps (closed form: x·f^N + Σ f^(N−1−s))."""
        n, big = self.lay.n, self.steps
        last = big - 1

        def run(
            x: np.ndarray, f: float, adds: list[tuple[int, int, float]]
        ) -> tuple[np.ndarray, np.ndarray]:
            end = x * f**big
            before_last = x * f**last
            for q, s, w in adds:
                end[q] += w * f ** (last - s)
                if s < last:
                    before_last[q] += w * f ** (last - 1 - s)
            return end, before_last

        exc: list[tuple[int, int, float]] = []
        inh: list[tuple[int, int, float]] = []
        bumps: list[tuple[int, int, float]] = []
        for i in range(n):
            for s in steps[i]:
                bumps.append((i, s, 1.0))
                for e, syn in enumerate(self.lay.synapses):
                    if syn.pre == i:
                        (exc if self.w[e] >= 0.0 else inh).append((syn.post, s, self.w[e]))
        self.ie, ie_last = run(self.ie, self.fe, exc)
        self.ii, ii_last = run(self.ii, self.fi, inh)
        self.x_pre, _ = run(self.x_pre, self.fp, bumps)
        self.x_post, _ = run(self.x_post, self.fm, bumps)
        self.inp = np.asarray(self.ext) + ie_last + ii_last

    # --- state -------------------------------------------------------------------------------

    def state(self) -> dict[str, list[float]]:
        st = self.pop.get(["V_m", "U_m"])
        return {
            "v": [float(x) for x in st["V_m"]],
            "u": [float(x) for x in st["U_m"]],
            "bias": list(self.bias),
            "input": [float(x) for x in self.inp],
        }

    def arrays(self) -> dict[str, list[float]]:
        st = self.state()
        return {
            "v": st["v"],
            "u": st["u"],
            "bias": self.bias,
            "ext": self.ext,
            "Ie": self.ie.tolist(),
            "Ii": self.ii.tolist(),
            "xpre": self.x_pre.tolist(),
            "xpost": self.x_post.tolist(),
            "w": list(self.w),
        }

    def weights(self) -> list[float]:
        return list(self.w)

    def detail(self, trace_of: int | None) -> tuple[list[list[int]], list[float]]:
        steps = self.last_steps
        trace: list[float] = []
        if trace_of is not None:
            ev = self.mm.get("events")
            senders = np.asarray(ev["senders"], dtype=np.int64)
            times = np.asarray(ev["times"], dtype=float)
            vm = np.asarray(ev["V_m"], dtype=float)
            sel = senders == self.ids[trace_of]
            by_step = {
                round(t / self.h) - self.t0 - 1: v for t, v in zip(times[sel], vm[sel], strict=True)
            }
            # The multimeter hands over a step's sample one communication interval (here one
            # step) later: the window's last one is the neuron's V_m now.
            by_step[self.steps - 1] = float(self.pop[trace_of].get("V_m"))
            sps = self.p.steps_per_sample
            spiked = set(steps[trace_of])
            for r in range(self.steps // sps):
                s = (r + 1) * sps - 1
                hit = any(x in spiked for x in range(s + 1 - sps, s + 1))
                trace.append(float(np.float32(self.p.v_peak if hit else by_step[s])))
        return steps, trace


def _send(f: Any, msg: Any) -> None:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(struct.pack("<Q", len(data)))
    f.write(data)
    f.flush()


def _recv(f: Any) -> Any:
    head = f.read(8)
    if len(head) < 8:
        raise EOFError("the other side closed the pipe")
    (size,) = struct.unpack("<Q", head)
    return pickle.loads(f.read(size))


def _worker() -> None:
    """The worker process (`python -m swarmstep.brains.nest --worker`): one NestNetwork,
    driven by length-prefixed pickles on stdin, answered on stdout."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    # NEST prints its banner and messages on stdout: keep the pipe for the answers.
    sys.stdout = sys.stderr
    net: NestNetwork | None = None
    while True:
        try:
            name, args = _recv(inp)
        except EOFError:
            return
        if name == "close":
            _send(out, ("ok", None))
            return
        try:
            if name == "build":
                net = NestNetwork(*args)
                result = None
            else:
                assert net is not None
                result = getattr(net, name)(*args)
            _send(out, ("ok", result))
        except Exception as e:
            _send(out, ("err", f"{type(e).__name__}: {e}"))


class NestBrain(SimulatorBrain):
    """The paper's brain of one robot in NEST (see the module doc); its network runs in a
    worker process with a NEST kernel of its own."""

    simulator = "nest"

    def _build(self) -> None:
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        self._proc: subprocess.Popen[bytes] | None = subprocess.Popen(
            [sys.executable, "-m", "swarmstep.brains.nest", "--worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        self._call("build", self.setup["brain"], self.colours)

    def _call(self, name: str, *args: Any) -> Any:
        proc = self._proc
        if proc is None or proc.stdin is None or proc.stdout is None:
            raise SimulatorError(f"NEST worker of {self.robot} is closed")
        try:
            _send(proc.stdin, (name, args))
            status, result = _recv(proc.stdout)
        except (OSError, EOFError) as e:
            raise SimulatorError(
                f"NEST worker of {self.robot} died (exit {proc.poll()}): {e}"
            ) from e
        if status != "ok":
            raise SimulatorError(f"NEST worker of {self.robot}: {result}")
        return result

    def close(self) -> None:
        """Stop the worker process (also done when the brain is collected)."""
        proc = getattr(self, "_proc", None)
        if proc is not None and proc.poll() is None:
            try:
                self._call("close")
                proc.wait(timeout=5)
            except (RuntimeError, subprocess.TimeoutExpired):
                proc.kill()
                proc.wait()
        self._proc = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown, anything goes
            self.close()

    def _run_window(self, ext: list[float], learn: list[bool]) -> list[int]:
        return list(self._call("run_window", ext, learn))

    def _set_bias(self, neuron: int, bias: float) -> None:
        self._call("set_bias", neuron, bias)

    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=np.float64) for k, v in self._call("arrays").items()}

    def _neuron_state(self) -> dict[str, list[float]]:
        return dict(self._call("state"))

    def _weights(self) -> list[float]:
        return list(self._call("weights"))

    def _last_window_detail(self, trace_of: int | None) -> tuple[list[list[int]], list[float]]:
        steps, trace = self._call("detail", trace_of)
        return steps, trace


def main(argv: list[str] | None = None) -> None:
    """`python -m swarmstep.brains.nest …`: serve robots of a session with this brain."""
    from .cli import serve_main

    serve_main(NestBrain, argv)


if __name__ == "__main__":
    if sys.argv[1:] == ["--worker"]:
        _worker()
    else:
        main()
