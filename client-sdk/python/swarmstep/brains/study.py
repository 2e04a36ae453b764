"""The cross-simulator study of docs/REPLICATION.md: the paper's experiment run to N rewards
per seed with the Rust brain (in the server), the Brian2 brain and the NEST brain (remote
brains, one process per session), against a running `swarmstep serve`.

    swarmstep serve --http 127.0.0.1:8080 --zenoh tcp/127.0.0.1:7447 &
    python -m swarmstep.brains.study --url http://127.0.0.1:8080 --connect tcp/127.0.0.1:7447 \\
        --preset paper-sim1 --seeds 1..10 --rewards 60 --brain rust --brain brian2 --brain nest \\
        --out study-sim1.json

Per (brain, seed) it creates a session (`"brains": {robot: "remote"}` for a simulator brain),
starts `python -m swarmstep.brains.<simulator>` for every robot of it, runs it until N rewards
(`max_ticks` as budget), and keeps the session's summary: whether the division of labour held
and from which reward, the mean robot steps per cycle over the first and the last five cycles,
where the steps of the last five cycles went (search, travel, avoid: docs/STUDY.md), and the
wall time per tick and per robot step (a tick's wall time over its robots: the brains
of a session step one after another; with `--jobs N` N sessions share the machine, which
shows in that figure). A remote brain's counters must show no rejected message. The table it
prints is the one of docs/REPLICATION.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from ..errors import SimulatorError

SIMULATORS = ("brian2", "nest")


def _call(url: str, method: str = "GET", body: Any = None, token: str | None = None) -> Any:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method)
    req.add_header("Content-Type", "application/json")
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            text = r.read().decode()
    except urllib.error.HTTPError as e:
        raise SimulatorError(f"{method} {url}: {e.code} {e.read().decode()}") from e
    return json.loads(text) if text else None


def run_one(args: argparse.Namespace, brain: str, seed: int) -> dict[str, Any]:
    api = args.url.rstrip("/")
    body: dict[str, Any] = {"preset": args.preset, "seed": seed}
    preset = _call(f"{api}/v1/presets/{args.preset}", token=args.token)
    robots = [r["id"] for r in preset["robots"]]
    if brain != "rust":
        body["brains"] = {r: "remote" for r in robots}
        body["remote"] = {"deadline": "wait", "timeout_ms": args.timeout_ms}
    s = _call(f"{api}/v1/sessions", "POST", body, args.token)
    sid = s["id"]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        if brain != "rust":
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        f"swarmstep.brains.{brain}",
                        "--connect",
                        args.connect,
                        "--session",
                        sid,
                        "--robots",
                        ",".join(robots),
                        "--key",
                        s["attach_key"],
                    ]
                )
            )
            deadline = time.monotonic() + args.attach_timeout_s
            while _call(f"{api}/v1/sessions/{sid}", token=args.token)["status"] == (
                "waiting_for_brains"
            ):
                if time.monotonic() > deadline:
                    raise SimulatorError(f"{brain}: brains did not attach to {sid}")
                time.sleep(0.5)
        t0 = time.monotonic()
        until = {"until": {"rewards": args.rewards}, "max_ticks": args.max_ticks}
        _call(f"{api}/v1/sessions/{sid}/run", "POST", until, args.token)
        while True:
            st = _call(f"{api}/v1/sessions/{sid}", token=args.token)
            if st["status"] not in ("running", "waiting_for_brains"):
                break
            time.sleep(1.0)
        wall = time.monotonic() - t0
        summary = _call(f"{api}/v1/sessions/{sid}/summary", token=args.token)
        rejects = {
            r: {k: b.get(k, 0) for k in ("rejects", "foreign", "stale", "timeouts")}
            for r, b in (st.get("brains") or {}).items()
        }
        ticks = max(int(summary["ticks"]), 1)
        cycles = summary["cycles"]
        phases = {
            k: (statistics.mean(cycles[k][-5:]) if cycles.get(k) else None)
            for k in ("search", "travel", "avoid")
        }
        if cycles.get("lengths_every", 1) != 1:  # decimated: the last entries are not the last 5
            phases = dict.fromkeys(phases)
        return {
            "brain": brain,
            "seed": seed,
            "status": st["status"],
            "rewards": summary["rewards"],
            "ticks": summary["ticks"],
            "division_of_labour": summary["division_of_labour"],
            "division_of_labour_held_from": summary["division_of_labour_held_from"],
            "first5_mean": summary["cycles"]["first5_mean"],
            "last5_mean": summary["cycles"]["last5_mean"],
            **{f"last5_{k}": v for k, v in phases.items()},
            "wall_s_per_tick": wall / ticks,
            "wall_s_per_robot_step": wall / ticks / len(robots),
            "rejected": rejects,
            "state_hash": summary["state_hash"],
        }
    finally:
        for p in procs:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        _call(f"{api}/v1/sessions/{sid}", "DELETE", token=args.token)


def table(rows: list[dict[str, Any]], preset: str) -> str:
    out = [
        (
            f"| {preset} | seeds | division of labour | held from reward (median, range) | "
            "steps per cycle, first 5 → last 5 (mean) | last 5: search / travel / avoid | "
            "wall time per robot step |"
        ),
        "|---|---:|---:|---|---|---|---:|",
    ]
    for brain in dict.fromkeys(r["brain"] for r in rows):
        rs = [r for r in rows if r["brain"] == brain]
        held = [r["division_of_labour_held_from"] for r in rs if r["division_of_labour"]]
        first = [r["first5_mean"] for r in rs if r["first5_mean"] is not None]
        last = [r["last5_mean"] for r in rs if r["last5_mean"] is not None]
        at = f"{statistics.median(held):g} ({min(held)}–{max(held)})" if held else "—"
        cyc = (
            f"{statistics.mean(first):.1f} → {statistics.mean(last):.1f}" if first and last else "—"
        )
        wall = statistics.median(r["wall_s_per_robot_step"] for r in rs)
        ph = [[r.get(f"last5_{k}") for r in rs] for k in ("search", "travel", "avoid")]
        known = [[float(x) for x in v if x is not None] for v in ph]
        where = "—"
        if all(len(v) == len(rs) for v in known):
            where = " / ".join(f"{statistics.mean(v):.1f}" for v in known)
        out.append(
            f"| {brain} | {len(rs)} | {len(held)}/{len(rs)} | {at} | {cyc} | {where} "
            f"| {wall * 1e3:.1f} ms |"
        )
    same = same_runs(rows)
    if same:
        out += ["", *same]
    return "\n".join(out)


def same_runs(rows: list[dict[str, Any]]) -> list[str]:
    """Per simulator brain, in how many of the seeds run with the Rust brain too it ran the
    Rust brain's run: the same session `state_hash` (all state, every robot, at the end). The
    Brian2 brain's digest is the Rust brain's own, so for it this is a bit-for-bit check."""
    rust = {r["seed"]: r.get("state_hash") for r in rows if r["brain"] == "rust"}
    lines = []
    for brain in dict.fromkeys(r["brain"] for r in rows if r["brain"] != "rust"):
        both = [r for r in rows if r["brain"] == brain and rust.get(r["seed"])]
        if not both:
            continue
        same = [r["seed"] for r in both if r.get("state_hash") == rust[r["seed"]]]
        lines.append(
            f"{brain}: the Rust brain's run (the same state_hash) in {len(same)} of {len(both)}"
            f" seed{'' if len(both) == 1 else 's'}"
            + (f" ({', '.join(map(str, same))})" if 0 < len(same) < len(both) else "")
        )
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m swarmstep.brains.study", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--token", help="the server's --token, if it has one")
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the server's Zenoh")
    ap.add_argument("--preset", default="paper-sim1")
    ap.add_argument("--seeds", default="1..10", help="inclusive range A..B")
    ap.add_argument("--rewards", type=int, default=60)
    ap.add_argument("--max-ticks", type=int, default=20000)
    ap.add_argument("--timeout-ms", type=int, default=30000)
    ap.add_argument("--attach-timeout-s", type=float, default=300.0)
    ap.add_argument("--brain", action="append", choices=("rust", *SIMULATORS), help="repeatable")
    ap.add_argument("--out", help="write every run's figures here (JSON)")
    ap.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="sessions run at once (one brain process each)",
    )
    args = ap.parse_args(argv)
    a, _, b = args.seeds.partition("..")
    seeds = range(int(a), int(b or a) + 1)
    plan = [(brain, seed) for brain in args.brain or ["rust", *SIMULATORS] for seed in seeds]
    rows: list[dict[str, Any]] = []
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(lambda bs: run_one(args, *bs), plan):
            print(json.dumps(row), file=sys.stderr)
            rows.append(row)
            if args.out:
                with open(args.out, "w") as f:
                    json.dump(rows, f, indent=1)
    print(table(rows, args.preset))


if __name__ == "__main__":
    main()
