"""Replay a recorded run of the Rust reference brain into a simulator brain and measure how
closely their spikes agree, robot step by robot step.

    cargo run -p swarmstep-server --example record_frames -- --preset paper-sim1 --seed 1 \
        --ticks 300 --state > run.json
    python -m swarmstep.brains.replay run.json --simulator brian2 [--robot r1] [--json]

Each robot's brain is built from the recorded setup and given the recorded frames — the frames
the Rust brain was given, so the comparison is open loop: both brains see the same inputs
whatever they answer. Per robot the figures are: robot steps whose every neuron fired as
often as in the Rust brain; (step, neuron) pairs with equal counts; steps with the same wheel
speeds; spikes in all against the Rust brain's; the neurons whose counts differ most; and, with
`--state` recordings, steps whose every neuron's v and u are the same bits.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from typing import Any

from ..errors import UsageError
from .simulator import SimulatorBrain

SIMULATORS = {
    "brian2": ("swarmstep.brains.brian2", "Brian2Brain"),
    "nest": ("swarmstep.brains.nest", "NestBrain"),
}


def brain_class(simulator: str) -> type[SimulatorBrain]:
    if simulator not in SIMULATORS:
        raise UsageError(f"unknown simulator {simulator!r} (one of {sorted(SIMULATORS)})")
    module, name = SIMULATORS[simulator]
    cls: type[SimulatorBrain] = getattr(importlib.import_module(module), name)
    return cls


def replay(
    recording: dict[str, Any],
    simulator: str,
    robot: str | None = None,
    steps: int | None = None,
) -> list[dict[str, Any]]:
    """Agreement figures per robot (all robots of the recording unless `robot`)."""
    cls = brain_class(simulator)
    names: list[str] = recording["neurons"]
    out = []
    for ri, setup in enumerate(recording["setups"]):
        if robot is not None and setup["robot"] != robot:
            continue
        brain = cls(setup)
        n_steps = same_steps = same_pairs = pairs = same_wheels = same_state = 0
        ours = theirs = 0
        per_neuron = [0] * len(names)
        has_state = False
        wall = 0.0
        try:
            for st in recording["steps"][:steps]:
                frame, want = st["frames"][ri], st["robots"][ri]
                t = time.perf_counter()
                left, right = brain.step(frame)
                wall += time.perf_counter() - t
                got = brain.spike_counts()
                n_steps += 1
                same_steps += got == want["spikes"]
                for i, (a, b) in enumerate(zip(got, want["spikes"], strict=False)):
                    pairs += 1
                    same_pairs += a == b
                    per_neuron[i] += abs(a - b)
                ours += sum(got)
                theirs += sum(want["spikes"])
                same_wheels += (left, right) == (want["left"], want["right"])
                if "state" in want:
                    has_state = True
                    st_now = brain._neuron_state()
                    same = all(
                        n.net is None
                        or (st_now["v"][n.net] == vu[0] and st_now["u"][n.net] == vu[1])
                        for n, vu in zip(brain.layout.snapshot_neurons, want["state"], strict=False)
                    )
                    same_state += same
        finally:
            close = getattr(brain, "close", None)
            if close is not None:
                close()
        worst = sorted(((d, names[i]) for i, d in enumerate(per_neuron) if d), reverse=True)
        out.append(
            {
                "robot": setup["robot"],
                "simulator": simulator,
                "steps": n_steps,
                "steps_all_equal": same_steps,
                "pairs_equal": same_pairs,
                "pairs": pairs,
                "wheels_equal": same_wheels,
                "spikes": ours,
                "reference_spikes": theirs,
                "state_bits_equal": same_state if has_state else None,
                "most_different": [{"neuron": nm, "abs_diff": d} for d, nm in worst[:4]],
                "wall_s_per_step": wall / max(n_steps, 1),
            }
        )
    return out


def markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| simulator | robot | robot steps | all neurons equal | (step, neuron) equal | "
        "wheels equal | spikes (Rust) | v, u bits equal | most different (Σ|Δ|) |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---|"
    )

    def pct(a: int, b: int) -> str:
        return f"{a} ({100.0 * a / b:.1f} %)" if b else "—"

    lines = [head]
    for r in rows:
        bits = "—" if r["state_bits_equal"] is None else pct(r["state_bits_equal"], r["steps"])
        worst = ", ".join(f"{w['neuron']} {w['abs_diff']}" for w in r["most_different"]) or "none"
        lines.append(
            f"| {r['simulator']} | {r['robot']} | {r['steps']} "
            f"| {pct(r['steps_all_equal'], r['steps'])} "
            f"| {pct(r['pairs_equal'], r['pairs'])} | {pct(r['wheels_equal'], r['steps'])} "
            f"| {r['spikes']} ({r['reference_spikes']}) | {bits} | {worst} |"
        )
    return "\n".join(lines)


def wall_table(rows: list[dict[str, Any]], rust_s: float | None) -> str:
    """Wall time per robot step of each brain on the recorded frames (the Rust brain's as the
    recording measured it)."""
    lines = ["| brain | robot | wall time per robot step |", "|---|---|---:|"]
    if rust_s is not None:
        lines.append(f"| rust (recording) | first robot | {rust_s * 1e3:.3f} ms |")
    for r in rows:
        lines.append(f"| {r['simulator']} | {r['robot']} | {r['wall_s_per_step'] * 1e3:.1f} ms |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m swarmstep.brains.replay", description=__doc__.splitlines()[0]
    )
    ap.add_argument("recording", help="JSON written by the record_frames example")
    ap.add_argument(
        "--simulator",
        action="append",
        choices=sorted(SIMULATORS),
        help="repeatable; default: every simulator",
    )
    ap.add_argument("--robot", help="only this robot")
    ap.add_argument("--steps", type=int, help="only the first N robot steps")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    with open(args.recording) as f:
        rec = json.load(f)
    rows: list[dict[str, Any]] = []
    for sim in args.simulator or sorted(SIMULATORS):
        rows += replay(rec, sim, args.robot, args.steps)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(markdown(rows))
        print()
        print(wall_table(rows, rec.get("rust_wall_s_per_step")))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
