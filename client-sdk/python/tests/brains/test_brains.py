"""The Brian2 and the NEST brain against the Rust reference brain: MODEL.md's reference spike
counts through each simulator's own integration, a recorded paper-sim1 run replayed into each,
the snapshot form the server's inspector reads, digests and refused frames."""

from __future__ import annotations

import copy
import json
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from swarmstep.brains.params import parse_params
from swarmstep.brains.replay import brain_class, replay
from swarmstep.brains.simulator import FrameRejected, SimulatorBrain

SIMULATORS = ["brian2", "nest"]
#: MODEL.md §2: (bias, input, spikes in 300 ms from the bias's resting point).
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


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_reference_spike_counts_through_the_simulators_own_integration(
    simulator: str, setup_r1: dict[str, Any]
) -> None:
    p = parse_params(setup_r1["brain"])
    if simulator == "brian2":
        from swarmstep.brains.brian2 import reference_counts
    else:
        from swarmstep.brains.nest import reference_counts
    got = reference_counts(p, [(b, i) for b, i, _ in REFERENCE])
    assert got == [n for _, _, n in REFERENCE]


def test_nest_default_integration_misses_the_first_reference_count(
    setup_r1: dict[str, Any],
) -> None:
    """Why the NEST brain sets `consistent_integration = False`: NEST's default (u from the old
    v) gives 7 spikes for bias 20 / input 8, where MODEL.md says 8."""
    from swarmstep.brains import nest as nb

    p = parse_params(setup_r1["brain"])
    default = dict(nb.neuron_params(p), consistent_integration=True)
    orig = nb.neuron_params
    try:
        nb.neuron_params = lambda _p: default  # type: ignore[assignment]
        assert nb.reference_counts(p, [(20.0, 8.0)]) == [7]
    finally:
        nb.neuron_params = orig


def test_brian2_replays_the_reference_run_bit_for_bit(
    recording: dict[str, Any], ticks: int
) -> None:
    (row,) = replay(recording, "brian2", robot="r1")
    assert row["steps"] == ticks
    assert row["steps_all_equal"] == ticks, row
    assert row["state_bits_equal"] == ticks, row
    assert row["wheels_equal"] == ticks, row


def test_nest_replays_the_reference_run_closely(recording: dict[str, Any], ticks: int) -> None:
    """NEST integrates v in two half steps (see swarmstep.brains.nest): its neurons fire a
    little earlier, so counts differ now and then, mostly in the fast motor neurons."""
    (row,) = replay(recording, "nest", robot="r1")
    assert row["steps"] == ticks
    assert row["pairs_equal"] >= 0.95 * row["pairs"], row
    assert abs(row["spikes"] - row["reference_spikes"]) <= 0.03 * row["reference_spikes"], row
    assert row["steps_all_equal"] >= 0.25 * ticks, row
    assert row["state_bits_equal"] == 0  # another integration scheme: not the same bits


def test_nest_windows_read_no_kernel_status(
    setup_r1: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A NEST window must not read the kernel's status: NEST 3.10 logs every communication
    step in it (`spike_buffer_resize_log`), so each read costs more the longer the run, and a
    brain that read its clock from there slowed from 0.03 s to 0.27 s a window in 550 windows.
    The spike steps it reports come from its own clock instead, and stay right."""
    from swarmstep.brains.nest import NestNetwork, _import_nest

    nest = _import_nest()
    net = NestNetwork(setup_r1["brain"], setup_r1["colours"])
    kernel = sys.modules["nest.nestkernel_api"]
    reads = 0
    real = kernel.llapi_get_kernel_status

    def counted() -> Any:
        nonlocal reads
        reads += 1
        return real()

    monkeypatch.setattr(kernel, "llapi_get_kernel_status", counted)
    n = net.lay.n
    strong = [30.0] * n
    for w in range(3):
        counts = net.run_window(strong, [False] * n)
        assert sum(counts) > n, (w, counts)
        for i, steps in enumerate(net.last_steps):
            assert all(0 <= s < net.steps for s in steps), (w, i, steps)
    assert reads == 0
    monkeypatch.undo()
    # Checked against NEST's own clock, read once here: three windows have run.
    assert float(nest.biological_time) == pytest.approx(3 * net.steps * net.h)
    assert net.t0 == 2 * net.steps


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_stdp_learns_as_the_reference_brain(
    simulator: str, recording_stdp: dict[str, Any], ticks: int
) -> None:
    """With STDP on, the plastic weights after the learning windows: Brian2's are the Rust
    brain's to the bit (and so is its digest); NEST's, which steps a learning window Euler step
    by Euler step with the rule between steps, move where the Rust brain's move, by as much up
    to the spikes its integration moved."""
    setup = recording_stdp["setups"][0]
    assert setup["brain"]["stdp_enabled"] is True
    want = recording_stdp["snapshots"][0]["synapses"]
    b = brain_class(simulator)(copy.deepcopy(setup))
    try:
        first = [s["weight"] for s in b.snapshot(None)["synapses"]]
        for st in recording_stdp["steps"][:ticks]:
            b.step(st["frames"][0])
        got = b.snapshot(None)["synapses"]
        if simulator == "brian2":
            assert [s["weight"] for s in got] == [s["weight"] for s in want]
            assert b.digest() == recording_stdp["digests"][0]
        moved = [e for e, (w, f) in enumerate(zip(want, first, strict=True)) if w["weight"] != f]
        assert moved, "the recording must have learnt something"
        assert all(want[e]["plastic"] for e in moved)
        assert [
            e for e, (g, f) in enumerate(zip(got, first, strict=True)) if g["weight"] != f
        ] == moved
        for e in moved:
            g, w, f = got[e]["weight"], want[e]["weight"], first[e]
            assert (g - f) * (w - f) > 0, (e, f, g, w)
            assert abs(g - w) <= 0.5 * abs(w - f), (e, f, g, w)
    finally:
        close = getattr(b, "close", None)
        if close:
            close()


@pytest.fixture(params=SIMULATORS)
def brain_r1(request: pytest.FixtureRequest, setup_r1: dict[str, Any]) -> Iterator[SimulatorBrain]:
    b = brain_class(request.param)(copy.deepcopy(setup_r1))
    yield b
    close = getattr(b, "close", None)
    if close:
        close()


def _run(b: SimulatorBrain, recording: dict[str, Any], ticks: int) -> None:
    for st in recording["steps"][:ticks]:
        b.step(st["frames"][0])


def test_snapshot_has_the_reference_form(
    brain_r1: SimulatorBrain, recording: dict[str, Any], ticks: int, traced: str
) -> None:
    _run(brain_r1, recording, ticks)
    got = brain_r1.snapshot(traced)
    want = recording["snapshots"][0]
    assert set(got) == set(want) and got["tick"] == want["tick"] == ticks - 1
    assert got["colours"] == want["colours"]
    assert [n["name"] for n in got["neurons"]] == [n["name"] for n in want["neurons"]]
    for g, w in zip(got["neurons"], want["neurons"], strict=True):
        assert set(g) == set(w), g["name"]
        assert (g["role"], g["module"]) == (w["role"], w["module"])
        assert len(g["spike_times_ms"]) == g["spikes_last_step"]
    entry = next(n for n in got["neurons"] if n["name"] == traced)
    assert len(entry["trace"]) == 300 and entry["trace_dt_ms"] == 1.0
    # What the server parses: strict JSON, every sample a number (the window's last sample
    # is the neuron's potential at the end of the step, or v_peak if it spiked then).
    json.dumps(got, allow_nan=False)
    last_spiked = any(t > 299.0 for t in entry["spike_times_ms"])
    assert entry["trace"][-1] == (30.0 if last_spiked else float(np.float32(entry["v"])))
    assert [(s["pre"], s["post"], s["plastic"]) for s in got["synapses"]] == [
        (s["pre"], s["post"], s["plastic"]) for s in want["synapses"]
    ]
    assert brain_r1.snapshot(None)["neurons"][0].get("trace") is None
    if brain_r1.simulator == "brian2":
        assert got == want  # every value, the trace and the spike times included
        # Its digest is the Rust brain's: the same state, hashed the same way.
        assert brain_r1.digest() == recording["digests"][0]
    else:
        # The plastic weights went through the same STDP windows (r1 reached a target at
        # tick 9 and 20): same weights up to the spikes NEST's integration moved.
        for g, w in zip(got["synapses"], want["synapses"], strict=True):
            assert abs(g["weight"] - w["weight"]) <= 0.1 * max(1.0, abs(w["weight"])), (
                g,
                w,
            )


def test_brian2_windows_of_one_run_snapshots_and_restarts_are_the_rust_brain(
    recording: dict[str, Any],
    setup_r1: dict[str, Any],
    ticks: int,
    traced: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The Brian2 brain integrates its windows as one long `Network.run`, paused between
    windows; a snapshot stops that run (it runs the last window again) and the next window
    starts another; a run that reaches its last window ends by itself. None of it may change a
    bit: with runs of at most 4 windows and snapshots in the middle (two in a row, and on the
    window a run ended with), the brain ends on the Rust brain's digest and snapshot."""
    from swarmstep.brains import brian2 as bb

    monkeypatch.setattr(bb, "RUN_WINDOWS", 4)
    b = bb.Brian2Brain(copy.deepcopy(setup_r1))
    try:
        for k, st in enumerate(recording["steps"][:ticks]):
            b.step(st["frames"][0])
            if k in (2, 3, 7, 16):
                mid = b.snapshot(traced)
                assert mid["tick"] == k and len(mid["neurons"]) == len(
                    recording["snapshots"][0]["neurons"]
                )
        assert b.digest() == recording["digests"][0]
        assert b.snapshot(traced) == recording["snapshots"][0]
    finally:
        b.close()
    assert b._windows is None  # closed: no run left waiting in a thread


def test_digest_follows_the_state_and_a_refused_frame_changes_nothing(
    brain_r1: SimulatorBrain, recording: dict[str, Any], setup_r1: dict[str, Any]
) -> None:
    frames = [st["frames"][0] for st in recording["steps"]]
    d0 = brain_r1.digest()
    assert len(d0) == 64 and int(d0, 16) >= 0
    brain_r1.step(frames[0])
    d1 = brain_r1.digest()
    assert d1 != d0
    # The same frame again (a resend) is answered from the cache: no step.
    assert brain_r1.step(frames[0]) == brain_r1.step(copy.deepcopy(frames[0]))
    assert brain_r1.digest() == d1
    for bad, why in [
        ({**frames[1], "robot": "r2"}, "robot"),
        ({**frames[1], "colours": frames[1]["colours"][::-1]}, "colours"),
        ({**frames[1], "distance": [0.0, 1.5]}, "distance"),
        ({**frames[1], "signals": [2.0]}, "signals"),
        ({**frames[1], "tick": 0}, "tick"),
    ]:
        with pytest.raises(FrameRejected, match=why):
            brain_r1.step(bad)
    assert brain_r1.rejected == 5
    brain_r1.rejected = 0
    assert brain_r1.digest() == d1
    # A second brain of the same setup and frames: the same digest (deterministic).
    other = brain_class(brain_r1.simulator)(copy.deepcopy(setup_r1))
    try:
        other.step(frames[0])
        assert other.digest() == d1
    finally:
        close = getattr(other, "close", None)
        if close:
            close()


def test_brian2_brains_of_every_robot_share_one_compiled_code(recording: dict[str, Any]) -> None:
    """Brian2 compiles its generated code once for every brain: with r1's brain built (which
    compiles everything at its setup, the monitors of a snapshot included), building r2's, then
    taking its snapshot, adds nothing to the cache."""
    from brian2.codegen.runtime.cython_rt.extension_manager import get_cython_cache_dir

    from swarmstep.brains import brian2 as bb

    bb.configure()
    cache = get_cython_cache_dir()

    def compiled() -> set[str]:
        return {f for f in os.listdir(cache) if f.endswith(".so")}

    setups = recording["setups"]
    first = brain_class("brian2")(copy.deepcopy(setups[0]))
    before = compiled()
    second = brain_class("brian2")(copy.deepcopy(setups[1]))
    second.step(recording["steps"][0]["frames"][1])
    second.snapshot("MLN")
    assert compiled() == before, sorted(compiled() - before)
    for b in (first, second):
        b.close()
