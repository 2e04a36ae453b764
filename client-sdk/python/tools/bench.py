#!/usr/bin/env python3
"""Steps per second of the Python side (BENCHMARKS.md, "The Python side").

- ``gym``: the Gymnasium env on paper-sim1, one robot driven by a random policy
  (``action_space.sample()``), the other with the server's own brain;
- ``pettingzoo``: the PettingZoo env on paper-sim1, both robots driven from Python (constant
  actions);
- ``pettingzoo-6x6``: the PettingZoo env on swarm-6x6, its six robots driven by a random policy
  (one parallel step answers all six);
- ``vector``: a ``SwarmstepVectorEnv`` of ``--vector-envs`` paper-sim1 sessions (random policy,
  one robot each), its steps per second (each is ``--vector-envs`` environment steps);
- ``python-brain``: a ``swarmstep.Brain`` (the Braitenberg example's) serving both robots from
  one process while the session free-runs;
- ``swarmstep-brain``: the Rust runner with the reference spiking brain, same session shape;
- ``local``: the same session with both brains in the server, for reference.

    python3 tools/bench.py --binary target/release/swarmstep --ticks 2000 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import swarmstep
from swarmstep.gym import SwarmstepEnv, SwarmstepVectorEnv, parallel_env

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples" / "python"))
from braitenberg import Braitenberg


def timed_run(client: swarmstep.Client, id: str, ticks: int) -> float:
    """Run the session to ``ticks`` and return the wall time of the run, in seconds."""
    start = time.perf_counter()
    client.run(id, until={"ticks": ticks})
    while client.session(id).status != "finished":
        time.sleep(0.002)
    return time.perf_counter() - start


def pettingzoo(server: swarmstep.LocalServer, ticks: int) -> float:
    env = parallel_env("paper-sim1", server=server.url, connect=server.zenoh, max_cycles=ticks)
    try:
        env.reset(seed=1)
        actions = {a: np.array([0.1, 0.09], dtype=np.float32) for a in env.possible_agents}
        start = time.perf_counter()
        while env.agents:
            env.step(actions)
        return time.perf_counter() - start
    finally:
        env.close()


def gym_env(server: swarmstep.LocalServer, ticks: int) -> float:
    env = SwarmstepEnv("paper-sim1", server=server.url, connect=server.zenoh)
    try:
        env.reset(seed=1)
        env.action_space.seed(1)
        for _ in range(20):  # warm up
            env.step(env.action_space.sample())
        start = time.perf_counter()
        for _ in range(ticks):
            env.step(env.action_space.sample())
        return time.perf_counter() - start
    finally:
        env.close()


VECTOR_ENVS = 16


def vector(server: swarmstep.LocalServer, ticks: int) -> float:
    """``VECTOR_ENVS`` sessions in one SwarmstepVectorEnv; the time of ``ticks`` vector steps,
    so steps/s here are vector steps (× VECTOR_ENVS environment steps)."""
    env = SwarmstepVectorEnv(
        "paper-sim1", VECTOR_ENVS, server=server.url, connect=server.zenoh, copy=False
    )
    try:
        env.reset(seed=1)
        env.action_space.seed(1)
        for _ in range(5):  # warm up
            env.step(env.action_space.sample())
        start = time.perf_counter()
        for _ in range(ticks):
            env.step(env.action_space.sample())
        return time.perf_counter() - start
    finally:
        env.close()


def pettingzoo_6x6(server: swarmstep.LocalServer, ticks: int) -> float:
    env = parallel_env("swarm-6x6", server=server.url, connect=server.zenoh, max_cycles=ticks)
    try:
        env.reset(seed=1)
        spaces = {a: env.action_space(a) for a in env.possible_agents}
        for i, space in enumerate(spaces.values()):
            space.seed(i)
        start = time.perf_counter()
        while env.agents:
            env.step({a: spaces[a].sample() for a in env.agents})
        return time.perf_counter() - start
    finally:
        env.close()


def python_brain(server: swarmstep.LocalServer, ticks: int) -> float:
    c = swarmstep.Client(server.url)
    s = c.create_session("paper-sim1", brains={"r1": "remote", "r2": "remote"})
    stop = threading.Event()
    t = threading.Thread(
        target=swarmstep.serve,
        args=(Braitenberg,),
        kwargs={"session": s.id, "key": s.attach_key, "connect": server.zenoh, "stop": stop},
        daemon=True,
    )
    t.start()
    while c.session(s.id).status != "paused":
        time.sleep(0.01)
    c.step(s.id, 20)  # warm up
    try:
        return timed_run(c, s.id, ticks + 20)
    finally:
        stop.set()
        t.join(10)
        c.delete_session(s.id)


def rust_brain(server: swarmstep.LocalServer, ticks: int) -> float:
    c = swarmstep.Client(server.url)
    s = c.create_session("paper-sim1", brains={"r1": "remote", "r2": "remote"})
    exe = Path(server.binary).with_name("swarmstep-brain")
    p = subprocess.Popen(
        [str(exe), "--connect", server.zenoh, "--session", s.id, "--robots", "r1,r2",
         "--key", s.attach_key],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        while c.session(s.id).status != "paused":
            time.sleep(0.01)
        c.step(s.id, 20)
        return timed_run(c, s.id, ticks + 20)
    finally:
        p.kill()
        p.wait()
        c.delete_session(s.id)


def local(server: swarmstep.LocalServer, ticks: int) -> float:
    c = swarmstep.Client(server.url)
    s = c.create_session("paper-sim1")
    c.step(s.id, 20)
    try:
        return timed_run(c, s.id, ticks + 20)
    finally:
        c.delete_session(s.id)


CASES: dict[str, Callable[[swarmstep.LocalServer, int], float]] = {
    "gym": gym_env,
    "pettingzoo": pettingzoo,
    "pettingzoo-6x6": pettingzoo_6x6,
    "vector": vector,
    "python-brain": python_brain,
    "swarmstep-brain": rust_brain,
    "local": local,
}


def main() -> None:
    global VECTOR_ENVS
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--binary", help="the swarmstep binary (default: $SWARMSTEP_BIN or PATH)")
    p.add_argument("--ticks", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--only", choices=sorted(CASES), action="append")
    p.add_argument("--vector-envs", type=int, default=VECTOR_ENVS)
    args = p.parse_args()
    VECTOR_ENVS = args.vector_envs
    results = {}
    with swarmstep.LocalServer(args.binary) as server:
        for name in args.only or list(CASES):
            times = [CASES[name](server, args.ticks) for _ in range(args.repeat)]
            rates = sorted(args.ticks / t for t in times)
            results[name] = {
                "ticks": args.ticks,
                "steps_per_s_median": round(statistics.median(rates), 1),
                "steps_per_s_all": [round(r, 1) for r in rates],
                "ms_per_step_median": round(1000 / statistics.median(rates), 3),
            }
            print(f"{name:16} {results[name]['steps_per_s_median']:8.1f} steps/s  {rates}")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
