"""docs/PYTHON.md's examples run as written, against a real server."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from swarmstep import LocalServer

PYTHON_MD = Path(__file__).resolve().parents[3] / "docs" / "PYTHON.md"
BLOCKS = re.findall(r"```python\n(.*?)```", PYTHON_MD.read_text(), re.S)


def test_the_document_has_its_examples() -> None:
    assert len(BLOCKS) >= 5


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_an_example_of_the_document_runs(code: str, server: LocalServer, binary: Path) -> None:
    env = dict(
        os.environ,
        SWARMSTEP_URL=server.url,
        SWARMSTEP_ZENOH=server.zenoh,
        SWARMSTEP_BIN=str(binary),
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, f"{code}\n--- stdout\n{done.stdout}\n--- stderr\n{done.stderr}"
