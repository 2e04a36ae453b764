"""The package as a user installs it: the wheel ships every file the package reads at run time,
and the tests (these, and the brains they start) run against that install, not the checkout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

import swarmstep
from swarmstep.brains import params

ROOT = Path(__file__).resolve().parents[3]
SOURCES = ROOT / "client-sdk" / "python" / "swarmstep"
#: The files the package reads at run time, at their place in the package, and their one copy
#: in the repository (the Rust brain embeds the same file).
DATA = {"swarmstep/data/pretrained_weights.json": ROOT / "client-sdk/data/pretrained_weights.json"}


def wheel() -> Path:
    given = os.environ.get("SWARMSTEP_WHEEL")
    assert given, "SWARMSTEP_WHEEL is not set: run these tests with client-sdk/python/run-tests"
    return Path(given)


def test_the_wheel_ships_every_module_and_data_file() -> None:
    with zipfile.ZipFile(wheel()) as z:
        names = set(z.namelist())
        for packaged, repo in DATA.items():
            assert packaged in names, sorted(names)
            assert z.read(packaged) == repo.read_bytes(), packaged
    modules = {str(p.relative_to(SOURCES.parent)) for p in SOURCES.rglob("*.py")}
    assert modules - names == set(), "modules missing from the wheel"
    # Nor one the sources no longer have (packed from a stale build/, say a module split up).
    assert {n for n in names if n.endswith(".py")} - modules == set(), "stale modules"
    assert "swarmstep/py.typed" in names


def test_the_package_under_test_is_the_installed_wheel() -> None:
    here = Path(swarmstep.__file__).resolve()
    assert not here.is_relative_to(SOURCES), f"imported from the checkout: {here}"
    dist = metadata.distribution("swarmstep")
    direct = dist.read_text("direct_url.json")
    assert direct is not None and not json.loads(direct).get("dir_info", {}).get("editable")
    recorded = {str(f) for f in dist.files or []}
    assert set(DATA) <= recorded
    # A process the tests start (a brain: `python -m swarmstep.brains.…`) imports it too.
    out = subprocess.run(
        [sys.executable, "-c", "import swarmstep; print(swarmstep.__file__)"],
        cwd=SOURCES.parent, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert Path(out.stdout.strip()).resolve() == here


def test_the_pretrained_weights_come_from_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SWARMSTEP_PRETRAINED_WEIGHTS", raising=False)
    path = params.pretrained_weights_path()
    assert path == Path(params.__file__).resolve().parents[1] / "data" / "pretrained_weights.json"
    assert path.read_bytes() == DATA["swarmstep/data/pretrained_weights.json"].read_bytes()


@pytest.mark.parametrize(
    ("module", "missing", "extra"),
    [
        ("swarmstep.gym", "gymnasium", "gym"),
        ("swarmstep.gym", "pettingzoo", "gym"),
        ("swarmstep.brains.brian2", "brian2", "brian2"),
        ("swarmstep.brains.nest", "numpy", "nest"),
    ],
)
def test_a_missing_extra_names_the_pip_install_that_brings_it(
    module: str, missing: str, extra: str
) -> None:
    # The module of the extra made unimportable, as in an install without that extra.
    code = (
        f"import sys; sys.modules[{missing!r}] = None\n"
        "import swarmstep\n"
        "try:\n"
        f"    import {module}\n"
        "except swarmstep.MissingExtra as e:\n"
        "    assert isinstance(e, ImportError)\n"
        "    print(e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert f'pip install "swarmstep[{extra}]"' in out, out
    assert f"no module {missing!r}" in out, out


def test_a_wheel_built_from_the_sdist_ships_the_data_too(tmp_path: Path) -> None:
    # An sdist has no ../data beside it: the build hook puts the files into it.
    build = (
        "import sys; from setuptools import build_meta; print(build_meta.build_sdist(sys.argv[1]))"
    )
    made = subprocess.run(
        [sys.executable, "-c", build, str(tmp_path)],
        cwd=SOURCES.parent, capture_output=True, text=True, check=True,
    )  # fmt: skip
    sdist = tmp_path / made.stdout.strip().splitlines()[-1]
    with tarfile.open(sdist) as tar:
        tar.extractall(tmp_path / "src", filter="data")
    (tree,) = (tmp_path / "src").iterdir()
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-build-isolation", "--no-deps",
         "-w", str(tmp_path / "wheel"), str(tree)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    (built,) = (tmp_path / "wheel").glob("swarmstep-*.whl")
    with zipfile.ZipFile(built) as z:
        for packaged, repo in DATA.items():
            assert z.read(packaged) == repo.read_bytes(), packaged
