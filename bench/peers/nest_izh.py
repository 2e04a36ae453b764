"""swarmstep's neuron-update workload in NEST (see README.md): throughput and closed loop.

    python nest_izh.py --workload peer_workload.json

Prints one JSON object on the last line of stdout. NEST's built-in `izhikevich` model has the
printed equation and reset, with `consistent_integration = True` (plain forward Euler: u is
updated with the *old* v, where swarmstep uses the new one) and `V_min` as swarmstep's
`v_floor`; the bias and the sensor current of a robot step are its `I_e`. Its synaptic input is
a jump of v by the weight (delta synapses): it has no current-based exponential synapses. The
network keeps swarmstep's synapses (same pairs, excitatory and inhibitory, delay one step);
each weight becomes the jump `w * tau` (the charge the current synapse delivers: tau 5 ms
excitatory, 20 ms inhibitory), so the strong paths still fire their targets and the
inhibition still silences. The spike traffic this gives is reported next to swarmstep's.
One thread (`local_num_threads = 1`).
"""

import argparse
import contextlib
import json
import os
import sys

import numpy as np

import workload as wl

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("PYNEST_QUIET", "1")
import nest  # noqa: E402

# Calls per `nest.RunManager()` context in the closed loop (see `closed_loop`).
CHUNK = 100


def reset(dt_ms):
    nest.ResetKernel()
    nest.verbosity = nest.VerbosityLevel.ERROR
    nest.set(resolution=dt_ms, local_num_threads=1, print_time=False)


def neuron_params(p):
    return {
        "a": p["izh_a"],
        "b": p["izh_b"],
        "c": p["izh_c"],
        "d": p["izh_d"],
        "V_th": p["v_peak"],
        "V_min": p["v_floor"],
        "consistent_integration": True,
    }


def build(br, ext):
    """`br.n` brains with inputs `ext`: (neurons, spike recorder)."""
    p = br.params
    pop = nest.Create("izhikevich", br.neurons, params=neuron_params(p))
    pop.set(V_m=br.v0, U_m=br.u0, I_e=br.bias + ext)
    ids = np.array(pop.tolist())
    tau = np.where(br.w >= 0, p["tau_syn_ms"], p["tau_syn_inh_ms"])
    nest.Connect(
        ids[br.pre],
        ids[br.post],
        "one_to_one",
        {
            "synapse_model": "static_synapse",
            "weight": br.w * tau,
            "delay": np.full(len(br.w), p["dt_ms"]),
        },
    )
    sr = nest.Create("spike_recorder")
    nest.Connect(pop, sr)
    return pop, sr


def counts(pop, sr, n, seen=None):
    """Spikes per neuron since the last read. Outside a run context the recorder is cleared;
    inside `nest.RunManager` it cannot be, so only the events after the first `seen[0]` are
    counted (NEST still hands over all of them) and `seen[0]` moves on."""
    senders = np.asarray(sr.get("events")["senders"], dtype=np.int64)
    if seen is None:
        sr.n_events = 0
    else:
        senders, seen[0] = senders[seen[0] :], len(senders)
    return np.bincount(senders - pop[0].global_id, minlength=n)


def check_reference(p):
    reset(p["dt_ms"])
    pop = nest.Create("izhikevich", len(wl.REFERENCE), params=neuron_params(p))
    rest = [wl.resting_state(p, r[0]) for r in wl.REFERENCE]
    pop.set(
        V_m=[r[0] for r in rest], U_m=[r[1] for r in rest], I_e=[r[0] + r[1] for r in wl.REFERENCE]
    )
    sr = nest.Create("spike_recorder")
    nest.Connect(pop, sr)
    nest.Simulate(300.0)
    got = [int(x) for x in counts(pop, sr, len(pop))]
    want = [r[2] for r in wl.REFERENCE]
    return {"want": want, "got": got, "match": got == want}


def check_network(path):
    br = wl.load(path, 1)
    reset(br.params["dt_ms"])
    pop, sr = build(br, br.inputs())
    want = br.check["spikes"]
    per_step = []
    got = {n: [] for n in br.names}
    for _ in range(br.check["robot_steps"]):
        nest.Simulate(br.params["window_ms"])
        c = counts(pop, sr, br.neurons)
        per_step.append(int(c.sum()))
        for name, k in zip(br.names, c):
            got[name].append(int(k))
    bad = sorted(n for n in br.names if got[n] != want[n])
    return {
        "match": not bad,
        "mismatched": bad,
        "spikes_per_robot_step": per_step,
        "swarmstep_spikes_per_robot_step": [
            sum(want[n][t] for n in br.names) for t in range(len(want["MLN"]))
        ],
    }


def throughput(path, n, robot_steps, seed=1):
    br = wl.load(path, n)
    rng = np.random.default_rng(seed)
    reset(br.params["dt_ms"])
    with wl.Timer() as t_build:
        pop, sr = build(br, br.inputs(rng))
        nest.Simulate(br.params["dt_ms"])  # connection infrastructure, one Euler step
    with wl.Timer() as t_run:
        nest.Simulate(robot_steps * br.params["window_ms"])
    spikes = int(counts(pop, sr, br.neurons).sum())
    steps = robot_steps * br.steps_per_robot_step
    return {
        "neurons": br.neurons,
        "robot_steps": robot_steps,
        "build_s": t_build.s,
        "run_s": t_run.s,
        "updates_per_s": br.neurons * steps / t_run.s,
        "spikes_per_brain_per_robot_step": spikes / n / robot_steps,
    }, (pop, sr, br, rng)


def closed_loop(built, calls, budget_s, run_manager):
    """Per robot step: set every neuron's I_e (bias + inputs, fresh motor noise), advance
    300 ms, read the spikes and clear the recorder; wall time per call. The same calls
    advancing one Euler step (0.25 ms) give what a call costs beyond the integration
    (`call_cost_ms`).

    `run_manager`: `nest.Run` inside `nest.RunManager()` contexts (no preparation per call)
    of `CHUNK` calls each, the recorder cleared between them; else `nest.Simulate` per call.
    Inside a context the recorder cannot be cleared, so each read hands over every spike since
    the context began and only the new ones are counted: the chunks keep that read short."""
    pop, sr, br, rng = built
    ie = [br.bias + br.inputs(rng) for _ in range(min(calls, 64))]

    def loop(ms, calls):
        nest.Simulate(ms)  # warm-up call
        sr.n_events = 0
        done, set_s = 0, 0.0
        with wl.Timer() as t:
            while done < calls:
                with nest.RunManager() if run_manager else contextlib.nullcontext():
                    seen = [0] if run_manager else None
                    for _ in range(CHUNK if run_manager else 1):
                        t_set = wl.time.perf_counter()
                        pop.I_e = ie[done % len(ie)]
                        set_s += wl.time.perf_counter() - t_set
                        (nest.Run if run_manager else nest.Simulate)(ms)
                        c = counts(pop, sr, br.neurons, seen)
                        done += 1
                        if done == calls or wl.time.perf_counter() - t.t0 > budget_s:
                            break
                if run_manager:
                    sr.n_events = 0
                if wl.time.perf_counter() - t.t0 > budget_s:
                    break
        assert c.shape == (br.neurons,)
        return done, t.s / done, set_s / done

    done, per_call, set_call = loop(br.params["window_ms"], calls)
    done_dt, per_call_dt, _ = loop(br.params["dt_ms"], max(calls, 100))
    return {
        "neurons": br.neurons,
        "calls": done,
        "per_call_ms": per_call * 1e3,
        "set_inputs_ms": set_call * 1e3,
        "call_cost_ms": per_call_dt * 1e3,
        "call_cost_calls": done_dt,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workload", required=True)
    ap.add_argument("--dt-ms", type=float, default=0.25)
    ap.add_argument("--steps-1", type=int, default=200, help="robot steps, 1 brain")
    ap.add_argument("--steps-1000", type=int, default=5, help="robot steps, 1000 brains")
    ap.add_argument("--calls-1", type=int, default=1000)
    ap.add_argument("--calls-1000", type=int, default=10)
    ap.add_argument("--loop-budget-s", type=float, default=30.0)
    args = ap.parse_args()
    params = wl.load(args.workload, 1).params
    assert abs(params["dt_ms"] - args.dt_ms) < 1e-12
    out = {
        "engine": "nest",
        "version": nest.__version__,
        "mode": "izhikevich, 1 thread",
        "reference_counts": check_reference(params),
        "network_check": check_network(args.workload),
        "throughput": {},
        "closed_loop": {},
        "closed_loop_simulate": {},
    }
    for n, steps, calls in ((1, args.steps_1, args.calls_1), (1000, args.steps_1000, args.calls_1000)):
        fig, built = throughput(args.workload, n, steps)
        out["throughput"][str(n)] = fig
        print(f"nest, {n} brains: {fig['updates_per_s'] / 1e9:.4f} G/s", file=sys.stderr)
        out["closed_loop_simulate"][str(n)] = closed_loop(built, calls, args.loop_budget_s, False)
        out["closed_loop"][str(n)] = closed_loop(built, calls, args.loop_budget_s, True)
        print(f"nest, {n} brains, closed loop: {out['closed_loop'][str(n)]}", file=sys.stderr)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
