"""swarmstep.sweep on a local Ray (2 CPUs, started here): the merged sweep is the unsharded
``swarmstep sweep --json``, apart from ``timing``; a failed part is retried, and named when it
fails every time."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import ray

import swarmstep

SEEDS = range(1, 4)
REWARDS = 3
GRID = {"brain.delta_vd": [1.2, 1.8]}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        yield
    finally:
        ray.shutdown()


def deterministic(sweep: dict[str, Any]) -> str:
    """The sweep without its wall times, as canonical JSON text."""
    return json.dumps({k: v for k, v in sweep.items() if k != "timing"}, sort_keys=True)


def unsharded(binary: Path) -> dict[str, Any]:
    out = subprocess.run(
        [
            str(binary),
            "sweep",
            "--preset",
            "paper-sim1",
            "--seeds",
            f"{SEEDS[0]}..{SEEDS[-1]}",
            "--rewards",
            str(REWARDS),
            "--set",
            "brain.delta_vd=1.2,1.8",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_a_sweep_on_ray_is_the_unsharded_sweep(local_ray: None, binary: Path) -> None:
    seen: list[swarmstep.PartProgress] = []
    merged = swarmstep.sweep(
        preset="paper-sim1",
        seeds=SEEDS,
        rewards=REWARDS,
        set=GRID,
        parts=3,
        binary=binary,
        progress=seen.append,
    )
    whole = unsharded(binary)
    assert deterministic(merged) == deterministic(whole)
    assert len(merged["runs"]) == 6
    # Each part reported once, all succeeded, the count of finished parts rising to 3.
    assert sorted(p.shard for p in seen) == ["1/3", "2/3", "3/3"]
    assert all(p.ok and p.attempt == 1 for p in seen)
    assert [p.done for p in seen] == [1, 2, 3]
    assert [p["shard"] for p in merged["timing"]["parts"]] == ["1/3", "2/3", "3/3"]
    assert len(merged["timing"]["runs"]) == 6


def flaky_binary(tmp_path: Path, binary: Path, fails: int) -> Path:
    """The real binary behind a script that makes part 2/3 fail its first ``fails`` attempts
    (counted in a file), as a worker that crashed or lost its disk would."""
    count = tmp_path / "attempts"
    count.write_text("0")
    script = tmp_path / "swarmstep"
    script.write_text(
        "#!/bin/sh\n"
        'case " $* " in\n'
        '  *" --shard 2/3 "*)\n'
        f'    n=$(cat "{count}"); echo $((n + 1)) > "{count}"\n'
        f'    if [ "$n" -lt {fails} ]; then echo "disk full on this worker" >&2; exit 7; fi ;;\n'
        "esac\n"
        f'exec "{binary}" "$@"\n'
    )
    script.chmod(0o755)
    return script


def test_a_failed_part_is_retried(local_ray: None, binary: Path, tmp_path: Path) -> None:
    seen: list[swarmstep.PartProgress] = []
    merged = swarmstep.sweep(
        seeds=SEEDS,
        rewards=REWARDS,
        set=GRID,
        parts=3,
        binary=flaky_binary(tmp_path, binary, fails=1),
        progress=seen.append,
    )
    assert deterministic(merged) == deterministic(unsharded(binary))
    second = [p for p in seen if p.shard == "2/3"]
    assert [(p.attempt, p.ok) for p in second] == [(1, False), (2, True)]
    assert second[0].retrying and "disk full on this worker" in (second[0].error or "")


def test_a_part_failing_every_attempt_is_named(
    local_ray: None, binary: Path, tmp_path: Path
) -> None:
    with pytest.raises(swarmstep.SweepError) as caught:
        swarmstep.sweep(
            seeds=SEEDS,
            rewards=REWARDS,
            set=GRID,
            parts=3,
            binary=flaky_binary(tmp_path, binary, fails=99),
            retries=2,
        )
    assert list(caught.value.failed) == ["2/3"]
    assert "2/3" in str(caught.value) and "3 attempt(s)" in str(caught.value)
    assert "disk full on this worker" in caught.value.failed["2/3"]
    assert (tmp_path / "attempts").read_text().strip() == "3"


def test_bad_arguments_are_refused_before_any_part_runs(binary: Path) -> None:
    with pytest.raises(ValueError, match=r"brain\.delta_vdd"):
        swarmstep.sweep(set={"brain.delta_vdd": [1.2]}, binary=binary, parts=2)
    with pytest.raises(ValueError, match="seeds"):
        swarmstep.sweep(seeds=[1, 3], binary=binary)
    with pytest.raises(ValueError, match="preset and config"):
        swarmstep.sweep(preset="paper-sim1", config={}, binary=binary)


def test_without_ray_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"swarmstep\[ray\]"):
        swarmstep.sweep()
