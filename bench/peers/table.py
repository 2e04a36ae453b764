"""Print the comparison table of one `run.sh` run (Markdown) from the JSON files in OUT.

    python table.py OUT

OUT holds swarmstep-before.json and swarmstep-after.json (`swarmstep bench --only neurons
--json`, run before and after the peers), brian2.json, brian2-standalone-1.json,
brian2-standalone-1000.json, nest.json and peer_workload.json; a missing or failed peer
gives a row that says so.
"""

import json
import os
import sys


def load(out, name):
    try:
        with open(os.path.join(out, name)) as fh:
            lines = [line for line in fh.read().splitlines() if line.strip()]
        return json.loads(lines[-1]) if lines else None
    except (OSError, ValueError, IndexError):
        return None


def g(x):
    return f"{x / 1e9:.4f} G/s" if x >= 1e7 else f"{x / 1e6:.2f} M/s"


def ms(x):
    return f"{x * 1e3:.0f} µs" if x < 1 else f"{x:.2f} ms" if x < 100 else f"{x:.0f} ms"


def detail(f):
    """A closed-loop figure: per call, of which setting the inputs; a call advancing one dt."""
    return (f"{ms(f['per_call_ms'])} (inputs {ms(f['set_inputs_ms'])}); "
            f"0.25 ms call: {ms(f['call_cost_ms'])}")


def ratio(ours, theirs):
    return f"{ours / theirs:.2f}×" if theirs and theirs > 0 else "—"


def main():
    out = sys.argv[1]
    wl = load(out, "peer_workload.json")
    per_step = wl["neuron_updates_per_step"] if wl else 28 * 1200
    neurons = per_step // 1200
    runs = [r for r in (load(out, "swarmstep-before.json"), load(out, "swarmstep-after.json")) if r]
    if not runs:
        sys.exit("table.py: no swarmstep figures")
    ours = {
        k: sum(r["neuron_updates_per_s"][key] for r in runs) / len(runs)
        for k, key in (("1", "1"), ("1000", "1000_one_core"))
    }
    spread = {
        k: [r["neuron_updates_per_s"][key] for r in runs] for k, key in (("1", "1"), ("1000", "1000_one_core"))
    }
    b2 = load(out, "brian2.json")
    b2s = {n: load(out, f"brian2-standalone-{n}.json") for n in ("1", "1000")}
    ns = load(out, "nest.json")

    def fig(res, n, key="throughput"):
        try:
            return res[key][n]
        except (TypeError, KeyError):
            return None

    peers = [
        ("Brian2 2.9 runtime (Cython)", lambda n: fig(b2, n), lambda n: fig(b2, n, "closed_loop")),
        ("Brian2 2.9 standalone C++", lambda n: fig(b2s[n], n), lambda n: None),
        ("NEST 3.10", lambda n: fig(ns, n), lambda n: fig(ns, n, "closed_loop")),
    ]
    rows = []
    for n in ("1", "1000"):
        label = f"neuron updates/s, {n} brain{'s' if n != '1' else ''} ({int(n) * neurons} neurons), 1 core"
        for name, thr, _ in peers:
            f = thr(n)
            if f is None:
                rows.append((label, g(ours[n]), name, "did not run", "—", "—"))
            else:
                rows.append((label, g(ours[n]), name, g(f["updates_per_s"]), ratio(ours[n], f["updates_per_s"]),
                             f"{f['build_s']:.1f} s"))
    for n in ("1", "1000"):
        label = f"closed loop, one robot step (300 ms) of {n} brain{'s' if n != '1' else ''}: set inputs, advance, read spikes"
        ours_s = per_step * int(n) / ours[n]
        for name, _, loop in peers:
            f = loop(n)
            if f is None:
                if name.endswith("standalone C++"):
                    rows.append((label, ms(ours_s * 1e3), name, "cannot be stepped from outside", "—", "—"))
                continue
            per_call = f["per_call_ms"]
            rows.append((label, ms(ours_s * 1e3), name + (", `nest.Run` in `RunManager`" if "NEST" in name else ""),
                         detail(f),
                         ratio(per_call, ours_s * 1e3), "—"))
    if ns and "closed_loop_simulate" in ns:
        for n in ("1", "1000"):
            f = ns["closed_loop_simulate"].get(n)
            if f:
                label = f"closed loop as above, {n} brain{'s' if n != '1' else ''}"
                ours_s = per_step * int(n) / ours[n]
                rows.append((label, ms(ours_s * 1e3), "NEST 3.10, `nest.Simulate` per step",
                             detail(f),
                             ratio(f["per_call_ms"], ours_s * 1e3), "—"))

    print("| workload | swarmstep | peer | peer's figure | speed ratio, swarmstep ÷ peer | peer build/compile |")
    print("|---|---:|---|---:|---:|---:|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    print("swarmstep runs (before, after the peers): "
          + "; ".join(f"{n} brain(s): " + " / ".join(g(x) for x in spread[n]) for n in ("1", "1000")))
    for name, res in (("Brian2", b2), ("NEST", ns)):
        if not res:
            print(f"{name}: no result")
            continue
        rc, nc = res["reference_counts"], res["network_check"]
        print(f"{name}: MODEL.md reference spike counts {'match' if rc['match'] else 'differ: ' + str(rc['got'])}; "
              f"paper brain, first {len(nc['spikes_per_robot_step'])} robot steps (no motor noise): "
              f"{'every neuron matches swarmstep' if nc['match'] else 'differs in ' + ', '.join(nc['mismatched'])}; "
              f"spikes per robot step {nc['spikes_per_robot_step']} vs swarmstep's "
              f"{nc['swarmstep_spikes_per_robot_step']}")


if __name__ == "__main__":
    main()
