"""Fixtures of the simulator brains' tests: a run of the Rust reference brain recorded by the
`record_frames` example (built with cargo from this checkout), and its setups."""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[4]
#: Robot steps of the recorded run: long enough for target reaches (STDP windows) of both
#: robots and the first reward of paper-sim1 (tick 24), short enough for CI.
TICKS = 30
TRACED = "V2_yellow"


def _record(*extra: str) -> dict[str, Any]:
    cargo = shutil.which("cargo")
    assert cargo, "cargo is needed to record the reference brain's run"
    # Built with the whole workspace's features, as `cargo test --workspace` builds it: a
    # `cargo run -p swarmstep-server` would build the server and half its dependencies again
    # with the features of that one package.
    built = subprocess.run(
        [cargo, "build", "-q", "--workspace", "--example", "record_frames",
         "--message-format=json"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    )  # fmt: skip
    exe = next(
        m["executable"]
        for m in map(json.loads, built.stdout.splitlines())
        if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "record_frames"
    )
    out = subprocess.run(
        [exe, "--preset", "paper-sim1", "--seed", "1", "--ticks", str(TICKS),
         "--state", "--snapshot", TRACED, *extra],
        cwd=ROOT, check=True, capture_output=True, text=True,
    )  # fmt: skip
    data: dict[str, Any] = json.loads(out.stdout)
    return data


@pytest.fixture(scope="session")
def recording() -> dict[str, Any]:
    """paper-sim1, seed 1, the first TICKS robot steps, with every neuron's v and u per step
    and every robot's final BrainSnapshot (trace of TRACED)."""
    return _record()


@pytest.fixture(scope="session")
def recording_stdp() -> dict[str, Any]:
    """The same run with STDP on (the presets freeze it, MODEL.md §3): the windows in which a
    robot touches a target learn, and the plastic CS weights move."""
    return _record("--set", "brain.stdp_enabled=true")


@pytest.fixture(scope="session")
def ticks() -> int:
    return TICKS


@pytest.fixture(scope="session")
def traced() -> str:
    return TRACED


@pytest.fixture(scope="session")
def setup_r1(recording: dict[str, Any]) -> dict[str, Any]:
    s: dict[str, Any] = recording["setups"][0]
    assert s["robot"] == "r1"
    return s


@pytest.fixture
def brain(setup_r1: dict[str, Any]) -> dict[str, Any]:
    """The session's BrainParams JSON (paper-sim1), a fresh copy per test."""
    return copy.deepcopy(setup_r1["brain"])
