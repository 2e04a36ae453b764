"""One NEST kernel per brain: each NEST brain's network runs in a worker process of its own, so
brains stepped side by side in one process never share a kernel's clock or nodes."""

from __future__ import annotations

import copy
import os
from typing import Any

N_TICKS = 12


def test_each_nest_brain_has_a_kernel_of_its_own(
    recording: dict[str, Any], setup_r1: dict[str, Any]
) -> None:
    from swarmstep.brains.nest import NestBrain

    frames = [st["frames"][0] for st in recording["steps"][:N_TICKS]]
    a, b, alone = (NestBrain(copy.deepcopy(setup_r1)) for _ in range(3))
    try:
        pids = {brain._proc.pid for brain in (a, b, alone) if brain._proc is not None}
        assert len(pids) == 3 and os.getpid() not in pids, pids
        # Two brains' windows interleaved in this process, one brain's alone: a kernel shared
        # between a and b would run each of their windows on the other's clock and nodes.
        for f in frames:
            a.step(f)
            b.step(f)
        for f in frames:
            alone.step(f)
        assert a.digest() == b.digest() == alone.digest()
    finally:
        for brain in (a, b, alone):
            brain.close()
