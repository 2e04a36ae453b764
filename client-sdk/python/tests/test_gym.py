"""The environments under their peers' own checkers, and determinism, against a real server."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import swarmstep
import swarmstep.gym
from swarmstep import LocalServer
from swarmstep.gym import SwarmstepEnv, SwarmstepParallelEnv, SwarmstepVectorEnv, parallel_env


def on(server: LocalServer) -> dict[str, Any]:
    return {"server": server.url, "connect": server.zenoh}


def test_the_gymnasium_env_passes_check_env(server: LocalServer) -> None:
    env = gymnasium.make("swarmstep/paper-sim1-v0", **on(server))
    try:
        assert isinstance(env.unwrapped, SwarmstepEnv)
        check_env(env.unwrapped)
        obs, info = env.reset(seed=3)
        assert obs in env.observation_space and info["tick"] == 0
        assert env.unwrapped.render_mode is None
    finally:
        env.close()


def test_the_pettingzoo_env_passes_parallel_api_test(server: LocalServer) -> None:
    env = parallel_env("paper-sim1", **on(server), max_cycles=60)
    try:
        parallel_api_test(env, num_cycles=60)
        assert env.possible_agents == ["r1", "r2"]
    finally:
        env.close()


def _episode(
    env: SwarmstepParallelEnv, seed: int, actions: list[dict[str, np.ndarray]]
) -> list[Any]:
    obs, _ = env.reset(seed=seed)
    trace: list[Any] = [obs]
    for a in actions:
        obs, rewards, _, _, infos = env.step(a)
        trace.append((obs, rewards, [infos[r]["tick"] for r in env.possible_agents]))
    return trace


def _same(a: Any, b: Any) -> bool:
    """Exactly equal, arrays compared bit for bit."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return bool(a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes())
    return bool(a == b)


def test_same_seed_and_actions_give_the_same_observations_bit_for_bit(server: LocalServer) -> None:
    rng = np.random.default_rng(7)
    actions = [
        {r: rng.uniform(-0.3, 0.3, 2).astype(np.float32) for r in ("r1", "r2")} for _ in range(80)
    ]
    first = parallel_env("paper-sim1", **on(server))
    second = parallel_env("paper-sim1", **on(server))
    try:
        a = _episode(first, 9, actions)
        b = _episode(first, 9, actions)  # the same env, reset
        c = _episode(second, 9, actions)  # another env, another session
        assert _same(a, b) and _same(a, c)
        moved = [not _same(a[0]["r1"], step[0]["r1"]) for step in a[1:]]
        assert any(moved), "the observations never changed: the test would prove nothing"
        other = [(r * 0.5).astype(np.float32) for r in (x["r1"] for x in actions)]
        d = _episode(
            first, 9, [{"r1": o, "r2": x["r2"]} for o, x in zip(other, actions, strict=True)]
        )
        assert not _same(a, d)
    finally:
        first.close()
        second.close()


def test_rewards_are_the_sessions_signals_and_reset_takes_the_seed(server: LocalServer) -> None:
    env = SwarmstepEnv("paper-sim1", **on(server), robot="r1")
    try:
        env.reset(seed=21)
        assert env.runner.seed == 21
        client = env.runner.client
        assert env.session_id is not None
        zero = np.zeros(2, dtype=np.float32)
        _, reward, *_ = env.step(zero)
        assert reward == 0.0
        client.signal(env.session_id, 0.5, ["r1"])
        client.signal(env.session_id, -0.25)
        steps = [env.step(zero) for _ in range(2)]
        rewards = [step[1] for step in steps]
        signals = [step[4]["signals"] for step in steps]
        # Posted while a tick is open: delivered with the next tick the session computes.
        assert sorted(rewards) == [0.0, 0.25] and [0.5, -0.25] in signals, (rewards, signals)
        assert not any(step[2] or step[3] for step in steps)
        env.reset(seed=22)
        assert env.runner.seed == 22 and client.session(env.session_id).seed == 22
    finally:
        env.close()


def test_an_env_started_without_a_server_starts_and_stops_its_own(binary: Path) -> None:
    env = parallel_env("paper-sim2", binary=str(binary), max_cycles=5)
    local = env.runner._local
    assert local is not None and local.running()
    env.reset(seed=1)
    while env.agents:
        env.step({a: env.action_space(a).sample() for a in env.agents})
    env.close()
    assert not local.running()
    assert swarmstep.gym.frame_space(4)["vision"].shape == (4, 3)


def test_the_vector_env_is_each_session_alone_bit_for_bit_and_autoresets(
    server: LocalServer,
) -> None:
    n, steps, seed = 3, 12, 5
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.3, 0.3, (steps + 2, n, 2)).astype(np.float32)
    vec = SwarmstepVectorEnv("paper-sim1", n, **on(server), max_steps=steps)
    try:
        assert vec.observation_space.shape is None  # a Dict space, batched per key
        obs, infos = vec.reset(seed=seed)
        assert list(infos["tick"]) == [0] * n
        assert len(set(vec.session_ids)) == n
        trace = [obs]
        rewards, truncations = [], []
        for t in range(steps):
            obs, r, term, trunc, infos = vec.step(actions[t])
            trace.append(obs)
            rewards.append(r)
            truncations.append(trunc)
            assert list(infos["tick"]) == [t + 1] * n and not term.any()
        assert truncations[-1].all() and not any(x.any() for x in truncations[:-1])
        # NEXT_STEP autoreset: the step after the truncation is each environment's tick 0.
        obs, r, term, trunc, infos = vec.step(actions[steps])
        assert list(infos["tick"]) == [0] * n and not trunc.any() and not r.any()
        assert _same(obs, trace[0])
    finally:
        vec.close()
    for i in range(n):
        alone = SwarmstepEnv("paper-sim1", **on(server), max_steps=steps)
        try:
            o, _ = alone.reset(seed=seed + i)
            mine = [o]
            for t in range(steps):
                o, *_ = alone.step(actions[t][i])
                mine.append(o)
        finally:
            alone.close()
        theirs = [{k: v[i] for k, v in batch.items()} for batch in trace]
        assert _same(mine, theirs), f"environment {i} differs from its session alone"
    moved = [not _same(trace[0]["distance"], b["distance"]) for b in trace[1:]]
    assert any(moved), "the observations never changed: the test would prove nothing"
