"""docs/PYTHON.md's examples run as written, against a real server; every Python example of the
documents (docs/*.md, the READMEs) passes `mypy --strict` as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from swarmstep import LocalServer

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "client-sdk" / "python"
PYTHON_MD = ROOT / "docs" / "PYTHON.md"
FENCE = re.compile(r"```python\n(.*?)```", re.S)
BLOCKS = FENCE.findall(PYTHON_MD.read_text())
DOCUMENTS = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md", PACKAGE / "README.md"]


def test_every_python_example_of_the_documents_passes_mypy_strict(tmp_path: Path) -> None:
    files: list[str] = []
    for doc in DOCUMENTS:
        for i, code in enumerate(FENCE.findall(doc.read_text())):
            path = tmp_path / f"{doc.stem.lower().replace('-', '_')}_{i}.py"
            path.write_text(code)
            files.append(str(path))
    assert len(files) >= len(BLOCKS) + 2
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--config-file", str(PACKAGE / "pyproject.toml"),
         "--no-incremental", *files],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr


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
