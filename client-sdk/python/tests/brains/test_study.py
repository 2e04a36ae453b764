"""The study's table (docs/REPLICATION.md): its rows and the check that a simulator brain ran
the Rust brain's run."""

from __future__ import annotations

from typing import Any

from swarmstep.brains.study import same_runs, table


def _row(brain: str, seed: int, held: int | None, h: str, wall: float = 0.02) -> dict[str, Any]:
    return {
        "brain": brain,
        "seed": seed,
        "division_of_labour": held is not None,
        "division_of_labour_held_from": held,
        "first5_mean": 40.0 + seed,
        "last5_mean": 50.0 + seed,
        "last5_search": 20.0,
        "last5_travel": 25.0 + seed,
        "last5_avoid": 5.0 if brain != "nest" else None,
        "wall_s_per_robot_step": wall,
        "state_hash": h,
    }


def test_the_table_and_the_same_run_check() -> None:
    rows = [
        _row("rust", 1, 11, "a", 0.001),
        _row("rust", 2, 31, "b", 0.001),
        _row("rust", 3, None, "c", 0.001),
        _row("brian2", 1, 11, "a"),
        _row("brian2", 2, 31, "b"),
        _row("brian2", 3, None, "other"),
        _row("nest", 1, 12, "x"),
        _row("nest", 4, 20, "y"),
    ]
    lines = table(rows, "paper-sim1").splitlines()
    assert lines[2] == "| rust | 3 | 2/3 | 21 (11–31) | 42.0 → 52.0 | 20.0 / 27.0 / 5.0 | 1.0 ms |"
    assert (
        lines[3] == "| brian2 | 3 | 2/3 | 21 (11–31) | 42.0 → 52.0 | 20.0 / 27.0 / 5.0 | 20.0 ms |"
    )
    # A run without the figure (a decimated history) leaves the column empty.
    assert lines[4] == "| nest | 2 | 2/2 | 16 (12–20) | 42.5 → 52.5 | — | 20.0 ms |"
    assert same_runs(rows) == [
        "brian2: the Rust brain's run (the same state_hash) in 2 of 3 seeds (1, 2)",
        "nest: the Rust brain's run (the same state_hash) in 0 of 1 seed",
    ]
    assert lines[-2:] == same_runs(rows)
    # Without Rust rows there is nothing to compare with, and no such line.
    assert same_runs([r for r in rows if r["brain"] != "rust"]) == []
