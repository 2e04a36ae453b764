"""Scenarios of tests/test_fork.py, each run in a fresh interpreter (the pytest process has used
Zenoh already, so no child forked from it may): prints one JSON line with what happened.

    python tests/fork_child.py SCENARIO SERVER_URL ZENOH_ENDPOINT

- ``made``: the parent makes an environment (its spaces) and closes it without a reset, then a
  fork-context AsyncVectorEnv of two environments runs 20 ticks; the first environment's
  observations are compared, bit for bit, with the same seed and actions in this process.
- ``used``: the parent resets an environment (Zenoh opened), closes it, then a fork-context
  AsyncVectorEnv is refused with ForkError; a spawn-context one then runs.
"""

from __future__ import annotations

import functools
import json
import sys
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AsyncVectorEnv

from swarmstep.gym import SwarmstepEnv

TICKS = 20
ACTIONS = [np.array([[0.1, 0.08 + 0.001 * t], [0.05, 0.1]], dtype=np.float32) for t in range(TICKS)]


def vector(context: str, url: str, zenoh: str) -> AsyncVectorEnv:
    make = functools.partial(SwarmstepEnv, "paper-sim1", server=url, connect=zenoh)
    return AsyncVectorEnv([make, make], context=context)


def run_vector(env: gymnasium.vector.VectorEnv[Any, Any, Any]) -> list[list[float]]:
    obs, _ = env.reset(seed=11)  # the environments get seeds 11 and 12
    seen = [obs["distance"][0].tolist()]
    for a in ACTIONS:
        obs, *_ = env.step(a)
        seen.append(obs["distance"][0].tolist())
    return seen


def run_single(url: str, zenoh: str) -> list[list[float]]:
    env = SwarmstepEnv("paper-sim1", server=url, connect=zenoh)
    try:
        obs, _ = env.reset(seed=11)
        seen = [obs["distance"].tolist()]
        for a in ACTIONS:
            obs, *_ = env.step(a[0])
            seen.append(obs["distance"].tolist())
        return seen
    finally:
        env.close()


def main() -> None:
    scenario, url, zenoh = sys.argv[1:4]
    out: dict[str, Any] = {"scenario": scenario}
    probe = SwarmstepEnv("paper-sim1", server=url, connect=zenoh)
    out["spaces"] = str(probe.observation_space)
    if scenario == "used":
        probe.reset(seed=1)
    probe.close()
    if scenario == "made":
        env = vector("fork", url, zenoh)
        try:
            out["forked"] = run_vector(env)
        finally:
            env.close()
        out["single"] = run_single(url, zenoh)
    else:
        env = vector("fork", url, zenoh)
        try:
            run_vector(env)
            out["forked"] = "ran"
        except Exception as e:
            out["forked_error"] = [type(e).__name__, str(e)]
        finally:
            env.close(terminate=True)
        env = vector("spawn", url, zenoh)
        try:
            out["spawned"] = run_vector(env)
        finally:
            env.close()
        out["single"] = run_single(url, zenoh)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
