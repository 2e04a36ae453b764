"""The paper's robot brain integrated by Brian2 (2.9, runtime mode, Cython), as a remote brain.

    python -m swarmstep.brains.brian2 --connect tcp/127.0.0.1:7447 --session s1 \
        --robots r1,r2 --key KEY

How the network is written in Brian2 — the same arithmetic as the Rust reference brain, in the
same order, so that the two agree bit for bit (docs/REPLICATION.md measures it):
- one `NeuronGroup` of the robot's 28 Izhikevich neurons; the Euler step is a `run_regularly`
  operation in the `groups` slot, statement for statement `Izhikevich::euler`: the input
  `(ext + Ie) + Ii`, v first (floored at `v_floor`), then u with the *new* v. (Brian2's own
  `euler` state updater would update u with the old v, as NEST's default does.) The threshold
  `v >= v_peak` is checked after both updates, the reset is `v ← c, u ← u + d`;
- one excitatory and one inhibitory synaptic current per neuron (τ 5 and 20 ms), decayed by
  `exp(−dt/τ)` per step in the same operation; a spike adds its weight at the end of its step
  (one-step delay, as `Network::run_window`). A synapse is excitatory when its weight is ≥ 0
  (as in Rust, a −0.0 weight counts as excitatory and adds nothing);
- STDP in trace form on the plastic CS synapses: the traces decay every step and are bumped in
  the reset; depression on the presynaptic spike (after the weight was delivered), potentiation
  on the postsynaptic one, both gated per presynaptic neuron (the window's STDP gate). Brian2
  runs every `pre` pathway before every `post` pathway, which is Rust's order for these
  synapses (a vision neuron's index is below its interneuron's);
- the generated C++ is compiled without `-ffast-math`/`-march=native` and with contraction off
  (Brian2's defaults allow FMA and reassociation), and the loop-invariant optimisation, which
  rewrites expressions through sympy, is off.
The trace and spike times of a snapshot come from running the last window again from its
stored start (`Network.store`/`restore`) with monitors switched on, as the Rust brain does.

**One `Network.run` for many windows.** Every `Network.run` call first prepares each object
again (its code objects looked up through Brian2's codegen cache, ~30 ms on this package's
network, as long as integrating a whole window). So the brain does not call `run` per window:
`_Windows` runs the network in a thread of its own, as one run of up to 10^6 windows, and a
network operation in the `end` slot of each window's last Euler step hands the window over —
the caller reads the spike counts, sets the next window's inputs and biases while the run waits
there, and lets it go on. Nothing of the arithmetic changes (the operation only reads the clock;
a test checks the brain against the Rust brain bit for bit), and a snapshot, which runs the last
window again, first stops the run at that point (`Network.stop`) and starts the next one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import os
import queue
import threading
from typing import Any

from ..errors import MissingExtra, SimulatorError

os.environ.setdefault("OMP_NUM_THREADS", "1")
try:
    import brian2 as b2
    import numpy as np
except ImportError as e:  # without the [brian2] extra
    raise MissingExtra("swarmstep.brains.brian2", "brian2", e.name or "brian2") from e

from .network import decay_factor, resting_state
from .params import Params
from .simulator import SimulatorBrain

#: Versions this module was written and measured against (pyproject pins the same).
BRIAN2_VERSION = "2.9.0"

UPDATE = """
inp = (ext + Ie) + Ii
v = clip(v + dt_ms * (0.04 * v * v + 5.0 * v + 140.0 - u + (bias + inp)), v_floor, inf)
u = u + dt_ms * a * (b * v - u)
Ie = Ie * de
Ii = Ii * di
xpre = xpre * dp
xpost = xpost * dm
"""
RESET = """
v = c
u = u + d
xpre += 1
xpost += 1
nspk += 1
"""
# Depression at the presynaptic spike, after its weight was delivered; potentiation at the
# postsynaptic spike. `g` is 1 for a plastic synapse whose presynaptic neuron learns in this
# window, else 0: `g*new + (1-g)*w` is then exactly `new` or exactly `w`.
ON_PRE = (
    """
Ie_post += we
Ii_post += wi
"""
    "we = (plastic * learn_pre) * clip(we - a_minus * xpost_post, 0, inf)"
    " + (1 - plastic * learn_pre) * we\n"
)
ON_POST = """
we = (plastic * learn_pre) * clip(we + a_plus * xpre_pre, 0, w_max) + (1 - plastic * learn_pre) * we
"""


#: The one name prefix of every brain's Brian2 objects. Brian2's compiled code (cached on disk)
#: names its arrays after the objects, so with the same names every robot's brain — in one
#: process or many, rebuilt after a reset, or the isolated neurons of `reference_counts` —
#: reuses the code compiled once. Each brain has a `Network` of its own, and Brian2 checks
#: names only within a network, so equal names in one process do not clash. (A name with a
#: suffix that Brian2 makes unique in the process, such as a default clock's, would end up in
#: the code and defeat this: every object is named.)
PREFIX = "brain_"


def configure() -> None:
    """Brian2 preferences for bit-exact arithmetic (see the module doc)."""
    b2.prefs.codegen.target = "cython"
    b2.prefs.codegen.loop_invariant_optimisations = False
    b2.prefs.codegen.cpp.extra_compile_args_gcc = ["-w", "-O3", "-ffp-contract=off"]
    b2.prefs.codegen.cpp.extra_compile_args_msvc = ["/Od"]
    cache = os.environ.get("SWARMSTEP_BRIAN2_CACHE")
    if cache:
        b2.prefs.codegen.runtime.cython.cache_dir = cache
    b2.prefs.logging.console_log_level = "ERROR"
    # A run waits between windows for the next frame, so Ctrl+C must interrupt the process as
    # usual, not ask Brian2 to end the run at its next step.
    b2.prefs.core.stop_on_keyboard_interrupt = False
    b2.BrianLogger.suppress_name("brian2.codegen")


def namespace(p: Params) -> dict[str, float]:
    dt = p.dt_ms
    return {
        "a": p.izh_a,
        "b": p.izh_b,
        "c": p.izh_c,
        "d": p.izh_d,
        "v_peak": p.v_peak,
        "v_floor": p.v_floor,
        "dt_ms": dt,
        "de": decay_factor(dt, p.tau_syn_ms),
        "di": decay_factor(dt, p.tau_syn_inh_ms),
        "dp": decay_factor(dt, p.stdp_tau_plus_ms),
        "dm": decay_factor(dt, p.stdp_tau_minus_ms),
        "a_plus": p.stdp_a_plus,
        "a_minus": p.stdp_a_minus,
        "w_max": p.cs_w_max,
    }


def neuron_group(p: Params, n: int, ns: dict[str, float]) -> Any:
    """`n` Izhikevich neurons integrated as the reference brain does (see the module doc)."""
    g = b2.NeuronGroup(
        n,
        """
        v : 1
        u : 1
        bias : 1
        ext : 1
        inp : 1
        Ie : 1
        Ii : 1
        xpre : 1
        xpost : 1
        learn : 1
        nspk : integer
        """,
        threshold="v >= v_peak",
        reset=RESET,
        namespace=ns,
        # A clock named as the objects (the default one is named with a suffix unique in the
        # process, which the monitors' code reads, and would be compiled again per brain).
        clock=b2.Clock(p.dt_ms * b2.ms, name=f"{PREFIX}clock"),
        name=f"{PREFIX}neurons",
    )
    g.run_regularly(UPDATE, when="groups", name=f"{PREFIX}euler")
    return g


def reference_counts(p: Params, cases: list[tuple[float, float]], ms: float = 300.0) -> list[int]:
    """Spikes in `ms` of isolated neurons of this brain's integration, each from its bias's
    resting point with constant input: MODEL.md §2's protocol."""
    configure()
    g = neuron_group(p, len(cases), namespace(p))
    rest = [resting_state(p, b) for b, _ in cases]
    g.v = np.array([r[0] for r in rest])
    g.u = np.array([r[1] for r in rest])
    g.bias = np.array([b for b, _ in cases])
    g.ext = np.array([i for _, i in cases])
    net = b2.Network(g)
    net.run(ms * b2.ms)
    return [int(x) for x in g.nspk[:]]


#: Windows one `Network.run` of `_Windows` lasts at most (then the next one starts).
RUN_WINDOWS = 1_000_000


class _Windows:
    """Runs a Brian2 network window by window as one long `Network.run` in a thread, paused at
    the end of each window (see the module doc). `window()` integrates the next window from
    the state the caller left; between two calls the run waits, and the caller may read and set
    any variable. `stop()` ends the run where it waits (the network then is exactly as after a
    `Network.run` of the windows so far); the next `window()` starts another."""

    def __init__(self, net: Any, clock: Any, steps: int):
        self.net, self.steps = net, steps
        # The clock's live step counter, which `Network.run` advances in place, and its dt (s),
        # by which it computes t.
        self._timestep = clock.variables["timestep"].get_value()
        self.dt_s = float(clock.variables["dt"].get_value()[0])
        self._clock = clock
        self._end = -1
        self._go: queue.Queue[bool] = queue.Queue()
        self._paused: queue.Queue[BaseException | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self.op = b2.NetworkOperation(
            self._at_step, when="end", order=1_000_000, clock=clock, name=f"{PREFIX}windows"
        )
        self.op.active = False
        net.add(self.op)

    def _at_step(self) -> None:
        step = int(self._timestep[0])
        if step != self._end:
            return
        last = step + 1 >= self._clock._i_end
        self._paused.put(None)
        if last:
            return  # the run ends here by itself; the next window starts another
        if self._go.get():
            self._end += self.steps
        else:
            self.net.stop()

    def _run(self) -> None:
        try:
            self.net.run(RUN_WINDOWS * self.steps * self.dt_s * b2.second, namespace={})
        except BaseException as e:  # handed to the caller, which raises it
            self._paused.put(e)

    def _wait(self) -> None:
        err = self._paused.get()
        if err is not None:
            self._thread = None
            self.op.active = False
            raise SimulatorError(f"Brian2's run failed: {err}") from err
        thread = self._thread
        if thread is not None and self._end + 1 >= self._clock._i_end:
            thread.join()
            self._thread = None

    def now(self) -> float:
        """The network's time (s) where it stands: after a stopped run Brian2 leaves `t_` a
        live view of the clock's t, which this reads once."""
        return float(np.asarray(self.net.t_).reshape(-1)[0])

    def window(self) -> None:
        """Integrate one window and return once it is done."""
        if self._thread is None:
            self._end = round(self.now() / self.dt_s) + self.steps - 1
            self.op.active = True
            self._thread = threading.Thread(target=self._run, name="brian2-windows", daemon=True)
            self._thread.start()
        else:
            self._go.put(True)
        self._wait()

    def stop(self) -> None:
        """End the run where it waits, if one is running; either way the network can then be
        run by hand (the hand-over operation is off)."""
        self.op.active = False
        thread = self._thread
        if thread is None:
            return
        self._go.put(False)
        thread.join()
        self._thread = None
        self.net.t_ = self.now()  # a number, as after a run that was not stopped
        # A failure at the run's very end (after the stop) is reported, not dropped.
        try:
            err = self._paused.get_nowait()
        except queue.Empty:
            err = None
        if err is not None:
            raise SimulatorError(f"Brian2's run failed: {err}") from err


class Brian2Brain(SimulatorBrain):
    """The paper's brain of one robot in Brian2 (see the module doc)."""

    simulator = "brian2"

    def _build(self) -> None:
        configure()
        p, lay = self.p, self.layout
        ns = namespace(p)
        g = neuron_group(p, lay.n, ns)
        rest = [resting_state(p, x) for x in lay.bias]
        g.v = np.array([r[0] for r in rest])
        g.u = np.array([r[1] for r in rest])
        g.bias = np.array(lay.bias)
        g.learn = 1.0
        objs: list[Any] = [g]
        syn = lay.synapses
        # One Synapses object for every synapse (two fewer code objects per Euler step than an
        # excitatory and an inhibitory one): `we` goes to the excitatory current, `wi` to the
        # inhibitory one, the other is −0.0, which adds nothing to any value (x + −0.0 == x,
        # signed zeros included).
        s = b2.Synapses(
            g,
            g,
            "we : 1\nwi : 1 (constant)\nplastic : 1 (constant)",
            on_pre=ON_PRE,
            on_post=ON_POST,
            namespace=ns,
            clock=g.clock,
            name=f"{PREFIX}synapses",
        )
        s.connect(i=np.array([e.pre for e in syn]), j=np.array([e.post for e in syn]))
        s.we = np.array([e.weight if e.weight >= 0.0 else -0.0 for e in syn])
        s.wi = np.array([e.weight if e.weight < 0.0 else -0.0 for e in syn])
        s.plastic = np.array([1.0 if e.plastic else 0.0 for e in syn])
        objs.append(s)
        self._spikes = b2.SpikeMonitor(g, name=f"{PREFIX}spikes")
        self._spikes.active = False
        self._trace = b2.StateMonitor(g, "v", record=True, when="end", name=f"{PREFIX}trace")
        self._trace.active = False
        objs += [self._spikes, self._trace]
        self.g, self.syn = g, s
        self.net = b2.Network(*objs)
        # Every code object compiled now, the monitors' too (a run of no duration compiles what
        # is active): the setup takes the compiler's time, once per cache, and no window or
        # snapshot query waits for it.
        self._spikes.active = self._trace.active = True
        self.net.run(0 * b2.ms)
        self._spikes.active = self._trace.active = False
        self._window = p.steps_per_window * p.dt_ms * b2.ms
        self._windows: _Windows | None = _Windows(self.net, g.clock, p.steps_per_window)
        self._ran = False
        # Brian2 calls gc.collect() at every run; with every live object (this build's and the
        # caller's) moved out of the collector's reach (`gc.freeze`) that costs microseconds,
        # not 0.3 s. Garbage is collected first, and `close` lets a dropped brain's go.
        gc.collect()
        gc.freeze()

    def close(self) -> None:
        """End the brain's run and let its Brian2 objects be collected (they were frozen at
        the build)."""
        windows = getattr(self, "_windows", None)
        if windows is not None:
            with contextlib.suppress(RuntimeError):  # a failed run has nothing left to stop
                windows.stop()
        self._windows = None
        self.net = self.g = self.syn = None
        gc.unfreeze()
        gc.collect()
        gc.freeze()

    def __del__(self) -> None:
        # A brain dropped without `close` would leave its run waiting in its thread for good.
        windows = getattr(self, "_windows", None)
        if windows is not None:
            with contextlib.suppress(Exception):  # at interpreter shutdown, anything goes
                windows.stop()

    def _live(self) -> _Windows:
        if self._windows is None:
            raise SimulatorError(f"the Brian2 brain of {self.robot} is closed")
        return self._windows

    def _run_window(self, ext: list[float], learn: list[bool]) -> list[int]:
        g = self.g
        g.ext = np.array(ext)
        # The gate, and STDP itself, as a 0/1 factor per presynaptic neuron.
        on = 1.0 if self.p.stdp_enabled else 0.0
        g.learn = np.array([on if x else 0.0 for x in learn])
        g.nspk = 0
        # Stored where the run waits (or stands), i.e. with the clock at the previous window's
        # last step: `_last_window_detail` puts the window's start time back.
        self.net.store("window")
        self._live().window()
        self._ran = True
        return [int(x) for x in g.nspk[:]]

    def _set_bias(self, neuron: int, bias: float) -> None:
        self.g.bias[neuron] = bias

    def set_stdp(self, enabled: bool) -> None:
        """Switch STDP on or off from the next window on (as `SpikingBrain::set_stdp`)."""
        self.p = dataclasses.replace(
            self.p, stdp_enabled=enabled, raw={**self.p.raw, "stdp_enabled": enabled}
        )

    def _state_arrays(self) -> dict[str, np.ndarray]:
        g = self.g
        out = {
            k: np.asarray(getattr(g, k)[:], dtype=np.float64)
            for k in ("v", "u", "bias", "ext", "inp", "Ie", "Ii", "xpre", "xpost")
        }
        out["w"] = np.asarray(self._weights(), dtype=np.float64)
        return out

    def _reference_columns(self) -> list[np.ndarray]:
        g = self.g
        return [
            np.asarray(getattr(g, k)[:], dtype=np.float64)
            for k in ("v", "u", "bias", "ext", "Ie", "Ii", "inp", "xpre", "xpost")
        ]

    def digest(self) -> str:
        """The Rust brain's digest of this state (`SimulatorBrain.reference_digest`): this
        brain is the Rust brain bit for bit, so a session it drives has the same `state_hash`
        as the all-local run."""
        return self.reference_digest()

    def _neuron_state(self) -> dict[str, list[float]]:
        g = self.g
        return {
            "v": [float(x) for x in g.v[:]],
            "u": [float(x) for x in g.u[:]],
            "bias": [float(x) for x in g.bias[:]],
            "input": [float(x) for x in g.inp[:]],
        }

    def _weights(self) -> list[float]:
        # A static synapse's weight is its layout's: `we` of one that is −0.0 (as Rust keeps
        # it) is rewritten +0.0 by the gated STDP update of ON_PRE (0·x + 1·(−0.0) = +0.0),
        # the same value with another sign bit.
        lay = self.layout
        we = self.syn.we[:]
        return [float(we[e]) if s.plastic else s.weight for e, s in enumerate(lay.synapses)]

    def _last_window_detail(self, trace_of: int | None) -> tuple[list[list[int]], list[float]]:
        """Run the last window again from its stored start with the monitors on, then put the
        network back as it was after the window."""
        n, p = self.layout.n, self.p
        windows = self._live()
        windows.stop()
        end = windows.now()
        self.net.store("after")
        try:
            self.net.restore("window")
            self.net.t_ = end - float(self._window)
            self._spikes.active = True
            self._trace.active = trace_of is not None
            self.net.run(self._window)
            t0 = self.net.t_ - float(self._window)
            steps: list[list[int]] = [[] for _ in range(n)]
            for i, t in zip(self._spikes.i[:], self._spikes.t_[:], strict=True):
                steps[int(i)].append(round((t - t0) / (p.dt_ms * 1e-3)))
            trace: list[float] = []
            if trace_of is not None:
                v = np.asarray(self._trace.v[trace_of])
                sps = p.steps_per_sample
                spiked = set(steps[trace_of])
                for r in range(p.steps_per_window // sps):
                    s = (r + 1) * sps - 1
                    hit = any(x in spiked for x in range(s + 1 - sps, s + 1))
                    trace.append(float(np.float32(p.v_peak if hit else v[s])))
            return steps, trace
        finally:
            self.net.restore("after")
            self._spikes.active = False
            self._trace.active = False


def main(argv: list[str] | None = None) -> None:
    """`python -m swarmstep.brains.brian2 …`: serve robots of a session with this brain."""
    from .cli import serve_main

    serve_main(Brian2Brain, argv)


if __name__ == "__main__":
    main()
