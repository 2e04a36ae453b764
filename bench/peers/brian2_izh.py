"""swarmstep's neuron-update workload in Brian2 (see README.md): throughput and closed loop.

    python brian2_izh.py --workload peer_workload.json            # runtime mode (Cython)
    python brian2_izh.py --workload peer_workload.json --standalone --brains 1000

Prints one JSON object on the last line of stdout. The neuron is MODEL.md §2's, integrated as
swarmstep integrates it (`Izhikevich::step`): forward Euler, v first, u with the new v, the
v_floor clamp, spike check after both, reset v <- c, u <- u + d. Synapses are current-based
with one excitatory (tau 5 ms) and one inhibitory (tau 20 ms) current per neuron, decayed by
exp(-dt/tau) per step, a spike adding its weight at the end of its step (one-step delay), as in
`Network::run_window`; the STDP traces decay every step and are bumped on a spike. The
weights do not change in this workload (the frame touches no target, so swarmstep's STDP gate
is shut), so the Brian2 synapses are static.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np

import workload as wl

os.environ.setdefault("OMP_NUM_THREADS", "1")
import brian2 as b2  # noqa: E402

b2.prefs.logging.console_log_level = "ERROR"
b2.BrianLogger.suppress_name("brian2.codegen")

UPDATE = """
v = clip(v + dt_ms * (0.04 * v * v + 5.0 * v + 140.0 - u + (bias + ((ext + Ie) + Ii))), v_floor, inf)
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


def namespace(p):
    dt = p["dt_ms"]
    return {
        "a": p["izh_a"],
        "b": p["izh_b"],
        "c": p["izh_c"],
        "d": p["izh_d"],
        "v_peak": p["v_peak"],
        "v_floor": p["v_floor"],
        "dt_ms": dt,
        "de": float(np.exp(-dt / p["tau_syn_ms"])),
        "di": float(np.exp(-dt / p["tau_syn_inh_ms"])),
        "dp": float(np.exp(-dt / p["stdp_tau_plus_ms"])),
        "dm": float(np.exp(-dt / p["stdp_tau_minus_ms"])),
    }


def group(n, params):
    g = b2.NeuronGroup(
        n,
        """
        v : 1
        u : 1
        bias : 1
        ext : 1
        Ie : 1
        Ii : 1
        xpre : 1
        xpost : 1
        nspk : integer
        """,
        threshold="v >= v_peak",
        reset=RESET,
        namespace=namespace(params),
    )
    g.run_regularly(UPDATE, when="groups")
    return g


def build(br, ext):
    """The network of `br` brains with inputs `ext`: (Network, NeuronGroup)."""
    g = group(br.neurons, br.params)
    g.v = br.v0
    g.u = br.u0
    g.bias = br.bias
    g.ext = ext
    objs = [g]
    for name, sel, target in (("exc", br.w >= 0, "Ie"), ("inh", br.w < 0, "Ii")):
        s = b2.Synapses(g, g, "w : 1 (constant)", on_pre=f"{target}_post += w", name=name)
        s.connect(i=br.pre[sel], j=br.post[sel])
        s.w = br.w[sel]
        objs.append(s)
    return b2.Network(*objs), g


def window():
    return 300.0 * b2.ms


def check_reference(params):
    """MODEL.md §2's isolated-neuron spike counts."""
    biases = np.array([r[0] for r in wl.REFERENCE])
    inputs = np.array([r[1] for r in wl.REFERENCE])
    g = group(len(biases), params)
    rest = [wl.resting_state(params, x) for x in biases]
    g.v = [r[0] for r in rest]
    g.u = [r[1] for r in rest]
    g.bias = biases
    g.ext = inputs
    net = b2.Network(g)
    net.run(300.0 * b2.ms)
    got = [int(x) for x in g.nspk[:]]
    want = [r[2] for r in wl.REFERENCE]
    return {"want": want, "got": got, "match": got == want}


def check_network(path):
    """Spikes per neuron in the first robot steps of one brain without motor noise, against
    swarmstep's (`check` of the workload file)."""
    br = wl.load(path, 1)
    net, g = build(br, br.inputs())
    want = br.check["spikes"]
    got = {n: [] for n in br.names}
    for _ in range(br.check["robot_steps"]):
        net.run(window())
        for name, k in zip(br.names, g.nspk[:]):
            got[name].append(int(k))
        g.nspk = 0
    bad = sorted(n for n in br.names if got[n] != want[n])
    return {
        "match": not bad,
        "mismatched": bad,
        "spikes_per_robot_step": [sum(got[n][t] for n in br.names) for t in range(len(got["MLN"]))],
        "swarmstep_spikes_per_robot_step": [
            sum(want[n][t] for n in br.names) for t in range(len(want["MLN"]))
        ],
    }


def throughput(path, n, robot_steps, seed=1):
    br = wl.load(path, n)
    rng = np.random.default_rng(seed)
    with wl.Timer() as t_build:
        net, g = build(br, br.inputs(rng))
        net.run(b2.defaultclock.dt)  # code generation and compilation, then one Euler step
    with wl.Timer() as t_run:
        net.run(robot_steps * window())
    steps = robot_steps * br.steps_per_robot_step
    spikes = int(np.sum(g.nspk[:]))
    return {
        "neurons": br.neurons,
        "robot_steps": robot_steps,
        "build_s": t_build.s,
        "run_s": t_run.s,
        "updates_per_s": br.neurons * steps / t_run.s,
        "spikes_per_brain_per_robot_step": spikes / n / (robot_steps + 1.0 / br.steps_per_robot_step),
    }, (net, g, br, rng)


def closed_loop(built, calls, budget_s):
    """Per robot step: set every neuron's input (fresh motor noise), run 300 ms, read the spike
    counts and clear them; wall time per call. The same calls advancing one Euler step
    (0.25 ms) instead give what a call costs beyond the integration (`call_cost_ms`)."""
    net, g, br, rng = built
    inputs = [br.inputs(rng) for _ in range(min(calls, 64))]

    def loop(duration, calls):
        net.run(duration)  # warm-up call
        done, set_s = 0, 0.0
        with wl.Timer() as t:
            while done < calls:
                t_set = wl.time.perf_counter()
                g.ext = inputs[done % len(inputs)]
                set_s += wl.time.perf_counter() - t_set
                net.run(duration)
                counts = g.nspk[:]
                g.nspk = 0
                done += 1
                if (wl.time.perf_counter() - t.t0) > budget_s:
                    break
        assert counts.shape == (br.neurons,)
        return done, t.s / done, set_s / done

    done, per_call, set_call = loop(window(), calls)
    done_dt, per_call_dt, _ = loop(b2.defaultclock.dt, max(calls, 100))
    return {
        "neurons": br.neurons,
        "calls": done,
        "per_call_ms": per_call * 1e3,
        "set_inputs_ms": set_call * 1e3,
        "call_cost_ms": per_call_dt * 1e3,
        "call_cost_calls": done_dt,
    }


def runtime(args):
    b2.prefs.codegen.target = "cython"
    cache = os.path.join(os.path.dirname(os.path.abspath(__file__)), ".venv", "brian2-cache")
    b2.prefs.codegen.runtime.cython.cache_dir = cache
    b2.defaultclock.dt = args.dt_ms * b2.ms
    params = wl.load(args.workload, 1).params
    assert abs(params["dt_ms"] - args.dt_ms) < 1e-12
    out = {
        "engine": "brian2",
        "version": b2.__version__,
        "mode": "runtime (cython)",
        "reference_counts": check_reference(params),
        "network_check": check_network(args.workload),
        "throughput": {},
        "closed_loop": {},
    }
    for n, steps, calls, budget in (
        (1, args.steps_1, args.calls_1, args.loop_budget_s),
        (1000, args.steps_1000, args.calls_1000, args.loop_budget_s),
    ):
        fig, built = throughput(args.workload, n, steps)
        out["throughput"][str(n)] = fig
        print(f"brian2 runtime, {n} brains: {fig['updates_per_s'] / 1e9:.4f} G/s", file=sys.stderr)
        out["closed_loop"][str(n)] = closed_loop(built, calls, budget)
        print(f"brian2 runtime, {n} brains, closed loop: {out['closed_loop'][str(n)]}", file=sys.stderr)
    return out


def standalone(args):
    """C++ standalone: the whole run compiled into one program. It cannot be stepped from
    outside (no Python between robot steps), so there is no closed-loop figure."""
    d = tempfile.mkdtemp(prefix="brian2-standalone-")
    b2.set_device("cpp_standalone", directory=d, build_on_run=False)
    b2.prefs.devices.cpp_standalone.openmp_threads = 0
    b2.defaultclock.dt = args.dt_ms * b2.ms
    n = args.brains
    steps = args.standalone_steps_1 if n == 1 else args.standalone_steps_1000
    br = wl.load(args.workload, n)
    net, g = build(br, br.inputs(np.random.default_rng(1)))
    net.run(steps * window())
    with wl.Timer() as t_build:
        b2.device.build(directory=d, compile=True, run=False)
    b2.device.run(directory=d, with_output=False)
    run_s = b2.device.timers["run_binary"]
    spikes = int(np.sum(g.nspk[:]))
    return {
        "engine": "brian2",
        "version": b2.__version__,
        "mode": "cpp_standalone",
        "throughput": {
            str(n): {
                "neurons": br.neurons,
                "robot_steps": steps,
                "build_s": t_build.s,
                "run_s": run_s,
                "updates_per_s": br.neurons * steps * br.steps_per_robot_step / run_s,
                "spikes_per_brain_per_robot_step": spikes / n / steps,
            }
        },
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workload", required=True)
    ap.add_argument("--dt-ms", type=float, default=0.25)
    ap.add_argument("--standalone", action="store_true")
    ap.add_argument("--brains", type=int, default=1, help="standalone: 1 or 1000")
    ap.add_argument("--steps-1", type=int, default=50, help="robot steps, 1 brain")
    ap.add_argument("--steps-1000", type=int, default=10, help="robot steps, 1000 brains")
    ap.add_argument("--standalone-steps-1", type=int, default=2000)
    ap.add_argument("--standalone-steps-1000", type=int, default=30)
    ap.add_argument("--calls-1", type=int, default=1000)
    ap.add_argument("--calls-1000", type=int, default=20)
    ap.add_argument("--loop-budget-s", type=float, default=30.0)
    args = ap.parse_args()
    out = standalone(args) if args.standalone else runtime(args)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
