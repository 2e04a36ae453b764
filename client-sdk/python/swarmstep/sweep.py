"""A ``swarmstep sweep`` run as Ray tasks: :func:`sweep` splits the sweep into parts
(``swarmstep sweep --shard K/N``), runs each part as one Ray task that calls the ``swarmstep``
binary on its worker, and merges the parts with ``swarmstep sweep merge`` on the driver. The
result is the unsharded sweep's JSON (``swarmstep sweep --json``), the same apart from ``timing``.

Ray is an optional extra (``pip install "swarmstep[ray]"``); without it :func:`sweep` raises an
:class:`ImportError` naming the extra. There is no fallback without Ray: ``swarmstep sweep``
itself already runs a sweep on every core of one machine.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import MissingExtra, SweepError, UsageError
from .local import find_binary

log = logging.getLogger("swarmstep.sweep")

RAY_MISSING = (
    "It runs its parts as Ray tasks; without Ray, `swarmstep sweep` runs the same sweep on every "
    "core of this machine."
)


@dataclass(frozen=True)
class PartProgress:
    """One attempt at one part has ended (given to ``progress`` and logged on
    ``swarmstep.sweep``)."""

    #: ``"K/N"``, as ``swarmstep sweep --shard`` takes it.
    shard: str
    #: 1 for the first attempt, 2 for the first retry, …
    attempt: int
    #: Whether this attempt succeeded.
    ok: bool
    #: Parts finished so far (successfully), and how many there are.
    done: int
    parts: int
    #: Wall time of this attempt as the driver saw it (queueing included).
    wall_seconds: float
    #: Why the attempt failed (``None`` if it succeeded).
    error: str | None = None
    #: Whether a failed attempt is tried again.
    retrying: bool = False


class PartFailed(RuntimeError):
    """A part's ``swarmstep sweep --shard K/N`` failed on its worker; ``detail`` is what the
    binary said (or why it did not start)."""

    def __init__(self, shard: str, detail: str) -> None:
        self.shard = shard
        self.detail = detail
        super().__init__(f"part {shard}: {detail}")

    def __reduce__(self) -> tuple[type[PartFailed], tuple[str, str]]:
        # Sent back from the worker by pickle, which would otherwise call __init__(message).
        return (PartFailed, (self.shard, self.detail))


def _seed_range(seeds: Iterable[int]) -> str:
    got = list(seeds)
    if not got:
        raise UsageError("seeds: no seeds given")
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in got):
        raise UsageError(f"seeds: every seed is a whole number >= 0, got {got[:5]!r}…")
    if got != list(range(got[0], got[0] + len(got))):
        raise UsageError(
            "seeds: a sweep runs a contiguous, increasing range of seeds (like range(1, 21)); "
            f"got {got[:5]!r}…"
        )
    return f"{got[0]}..{got[-1]}"


def _set_args(grid: Mapping[str, Sequence[Any]]) -> list[str]:
    """The ``--set PATH=V1,V2`` arguments of a grid."""
    args: list[str] = []
    for path, values in grid.items():
        if isinstance(values, str | bytes) or not isinstance(values, Sequence):
            raise UsageError(f"set[{path!r}]: want a list of values, got {values!r}")
        if not values:
            raise UsageError(f"set[{path!r}]: no values")
        text = ",".join(json.dumps(v, separators=(",", ":")) for v in values)
        args += ["--set", f"{path}={text}"]
    return args


def _resolve_on_worker(binary: str | None, driver_binary: str) -> str:
    """The binary a worker runs: the one given, else the worker's own ``$SWARMSTEP_BIN`` or
    ``swarmstep`` on its PATH, else the driver's path (right on one machine, or on a cluster
    with the same layout everywhere)."""
    if binary:
        return binary
    return os.environ.get("SWARMSTEP_BIN") or shutil.which("swarmstep") or driver_binary


def run_part(
    binary: str | None,
    driver_binary: str,
    args: Sequence[str],
    config_text: str | None,
    shard: str,
    threads: int,
) -> str:
    """Run ``swarmstep sweep ARGS --shard SHARD`` here and return the part (its JSON lines).

    This is the body of each Ray task. ``config_text`` is the scenario's JSON, written to a
    file of the worker's own; ``threads`` bounds the part's threads (``RAYON_NUM_THREADS``) to
    the CPUs Ray gave the task."""
    exe = _resolve_on_worker(binary, driver_binary)
    with tempfile.TemporaryDirectory(prefix="swarmstep-part-") as tmp:
        cmd = [exe, "sweep", *args, "--shard", shard, "--out", str(Path(tmp) / "part.jsonl")]
        if config_text is not None:
            cfg = Path(tmp) / "config.json"
            cfg.write_text(config_text)
            cmd += ["--config", str(cfg)]
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
        try:
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        except OSError as e:
            raise PartFailed(shard, f"cannot start {exe}: {e}") from e
        if done.returncode != 0:
            tail = done.stderr.strip()[-2000:] or "(no output on stderr)"
            raise PartFailed(shard, f"{exe} exited with {done.returncode}: {tail}")
        return (Path(tmp) / "part.jsonl").read_text()


#: A part beyond any sweep's last run: it runs nothing, so it only checks the arguments and
#: writes the header (with the sweep's number of runs).
NO_RUNS_SHARD = f"{2**40}/{2**40}"


def _count_runs(binary: str, args: Sequence[str], config_text: str | None) -> int:
    """Check the sweep's arguments with the binary and return its number of runs."""
    try:
        text = run_part(binary, binary, args, config_text, NO_RUNS_SHARD, 1)
    except PartFailed as e:
        raise UsageError(f"swarmstep sweep refused the arguments: {e.detail}") from e
    header: dict[str, Any] = json.loads(text.splitlines()[0])
    return int(header["part"]["of"])


def _why(e: BaseException) -> str:
    """The message of a task's failure (Ray wraps the task's own exception)."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, PartFailed):
        return cause.detail
    if isinstance(cause, BaseException):
        return str(cause)
    return str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__


def sweep(
    preset: str | None = None,
    config: str | os.PathLike[str] | Mapping[str, Any] | None = None,
    seeds: Iterable[int] = range(1, 21),
    rewards: int = 60,
    set: Mapping[str, Sequence[Any]] | None = None,
    ray_address: str | None = None,
    parts: int | None = None,
    binary: str | os.PathLike[str] | None = None,
    *,
    retries: int = 1,
    cpus_per_part: int = 1,
    progress: Callable[[PartProgress], None] | None = None,
    args: Sequence[str] = (),
) -> dict[str, Any]:
    """Run a sweep as Ray tasks and return it merged: the same dict as ``swarmstep sweep
    --json`` prints for the same sweep (``sweep``, ``cells``, ``runs`` are identical; ``timing``
    holds each run's and each part's wall time).

    - ``preset`` (default ``paper-sim1``) or ``config`` (a scenario config: a path to its JSON,
      or the config as a dict; sent to every worker), not both.
    - ``seeds``: a contiguous range (``range(1, 21)``); ``rewards``: stop each run there.
    - ``set``: the grid, ``{path: [values]}`` as ``--set path=v1,v2`` (e.g.
      ``{"brain.delta_vd": [1.2, 1.8]}``); ``args``: more ``swarmstep sweep`` arguments
      (``["--max-ticks", "200000"]``, ``["--late", "10"]``).
    - ``ray_address``: the cluster (``ray.init(address=…)``); ``None`` uses the Ray already
      initialised in this process, else starts a local one (and shuts it down at the end).
    - ``parts``: how many parts (default: the cluster's CPUs / ``cpus_per_part``, at most one
      per run); each part is a task asking ``cpus_per_part`` CPUs and runs that many threads.
    - ``binary``: the ``swarmstep`` binary; the driver runs it for the merge, the workers for
      their parts. Default: ``$SWARMSTEP_BIN`` or ``swarmstep`` on PATH, on each host.
    - A failed part is run again up to ``retries`` times; a part failed on every attempt is
      named in the :class:`~swarmstep.errors.SweepError` raised once every part has ended.
    - ``progress`` is called with a :class:`PartProgress` each time an attempt ends; the same is
      logged at INFO (warnings for failures) on the ``swarmstep.sweep`` logger.
    """
    try:
        import ray
    except ImportError as e:
        raise MissingExtra("swarmstep.sweep", "ray", e.name or "ray", RAY_MISSING) from e

    if preset is not None and config is not None:
        raise UsageError("preset and config: give one of them (config replaces the preset)")
    if not isinstance(rewards, int) or isinstance(rewards, bool) or rewards < 0:
        raise UsageError(f"rewards: want a whole number >= 0, got {rewards!r}")
    if not isinstance(retries, int) or retries < 0:
        raise UsageError(f"retries: want a whole number >= 0, got {retries!r}")
    if not isinstance(cpus_per_part, int) or cpus_per_part < 1:
        raise UsageError(f"cpus_per_part: want a whole number >= 1, got {cpus_per_part!r}")
    if parts is not None and (not isinstance(parts, int) or parts < 1):
        raise UsageError(f"parts: want a whole number >= 1, got {parts!r}")
    seed_range = _seed_range(seeds)
    set_args = _set_args(set or {})
    sweep_args = ["--seeds", seed_range, "--rewards", str(rewards), *set_args, *args]
    config_text: str | None = None
    if config is None:
        sweep_args = ["--preset", preset or "paper-sim1", *sweep_args]
    elif isinstance(config, Mapping):
        config_text = json.dumps(config)
    else:
        try:
            config_text = Path(config).read_text()
        except OSError as e:
            raise UsageError(f"config: cannot read {config}: {e}") from e
    driver_binary = str(find_binary(binary))
    given_binary = str(binary) if binary is not None else None
    # Checked here before any task starts (a bad path or value is refused naming it), and the
    # number of runs is the binary's own count.
    total_runs = _count_runs(driver_binary, sweep_args, config_text)
    started_ray = False
    if not ray.is_initialized():
        if ray_address is not None:
            ray.init(address=ray_address)
        else:
            ray.init()
        started_ray = True
    try:
        if parts is None:
            resources: dict[str, float] = ray.cluster_resources()  # type: ignore[no-untyped-call]
            cpus = float(resources.get("CPU", 1.0))
            parts = max(1, math.floor(cpus / cpus_per_part))
        n = max(1, min(parts, total_runs))
        task = ray.remote(num_cpus=cpus_per_part, max_retries=0)(run_part)

        def submit(k: int) -> Any:
            return task.remote(
                given_binary, driver_binary, sweep_args, config_text, f"{k}/{n}", cpus_per_part
            )

        pending: dict[Any, tuple[int, int, float]] = {}
        for k in range(1, n + 1):
            pending[submit(k)] = (k, 1, time.monotonic())
        results: dict[int, str] = {}
        failed: dict[str, str] = {}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            k, attempt, t0 = pending.pop(ref)
            shard = f"{k}/{n}"
            wall = time.monotonic() - t0
            try:
                results[k] = ray.get(ref)
            except Exception as e:
                why = _why(e)
                retrying = attempt <= retries
                _report(
                    progress,
                    PartProgress(shard, attempt, False, len(results), n, wall, why, retrying),
                )
                if retrying:
                    pending[submit(k)] = (k, attempt + 1, time.monotonic())
                else:
                    failed[shard] = why
                continue
            _report(progress, PartProgress(shard, attempt, True, len(results), n, wall))
        if failed:
            names = ", ".join(sorted(failed, key=lambda s: int(s.split("/")[0])))
            detail = "; ".join(f"{s}: {failed[s]}" for s in sorted(failed))
            raise SweepError(
                f"sweep part(s) {names} failed on all {retries + 1} attempt(s): {detail}",
                failed,
            )
        return _merge(driver_binary, results)
    finally:
        if started_ray:
            ray.shutdown()


def _report(progress: Callable[[PartProgress], None] | None, p: PartProgress) -> None:
    if p.ok:
        log.info(
            "sweep part %s done (%d of %d parts, %.1f s)", p.shard, p.done, p.parts, p.wall_seconds
        )
    else:
        log.warning(
            "sweep part %s failed (attempt %d%s): %s",
            p.shard,
            p.attempt,
            ", retrying" if p.retrying else "",
            p.error,
        )
    if progress is not None:
        progress(p)


def _merge(binary: str, results: Mapping[int, str]) -> dict[str, Any]:
    """``swarmstep sweep merge PARTS --json`` on the driver: the one merge there is."""
    with tempfile.TemporaryDirectory(prefix="swarmstep-merge-") as tmp:
        files = []
        for k, text in sorted(results.items()):
            path = Path(tmp) / f"part-{k}.jsonl"
            path.write_text(text)
            files.append(str(path))
        done = subprocess.run(
            [binary, "sweep", "merge", *files, "--json"],
            capture_output=True,
            text=True,
            check=False,
        )
    if done.returncode != 0:
        raise SweepError(f"swarmstep sweep merge refused the parts: {done.stderr.strip()}")
    lines = done.stdout.strip().splitlines()
    if not lines:
        raise SweepError("swarmstep sweep merge printed nothing")
    merged: dict[str, Any] = json.loads(lines[-1])
    return merged
