"""Fixtures of the Python package's tests: the real ``swarmstep`` binary, one server for the
session (``swarmstep serve`` on free loopback ports), and clients of it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

import swarmstep

ROOT = Path(__file__).resolve().parents[3]


def find_binary() -> Path:
    """``$SWARMSTEP_BIN``, else the repository's target/debug or target/release build."""
    given = os.environ.get("SWARMSTEP_BIN")
    if given:
        return Path(given)
    for profile in ("debug", "release"):
        candidate = ROOT / "target" / profile / "swarmstep"
        if candidate.exists():
            return candidate
    raise RuntimeError(
        "no swarmstep binary: run `cargo build` (or set SWARMSTEP_BIN) before the Python tests"
    )


@pytest.fixture(scope="session")
def binary() -> Path:
    return find_binary()


@pytest.fixture(scope="session")
def server(binary: Path) -> Iterator[swarmstep.LocalServer]:
    with swarmstep.LocalServer(binary) as s:
        yield s


@pytest.fixture()
def client(server: swarmstep.LocalServer) -> Iterator[swarmstep.Client]:
    with swarmstep.Client(server.url) as c:
        yield c
