"""Gymnasium and PettingZoo environments over a swarmstep session (``pip install swarmstep[gym]``).

- :class:`SwarmstepEnv` (Gymnasium): one robot driven from Python, the others keep the
  session's own brains. Registered on import as ``swarmstep/paper-sim1-v0`` and
  ``swarmstep/paper-sim2-v0`` (``gymnasium.make("swarmstep/paper-sim1-v0")``).
- :func:`parallel_env` / :class:`SwarmstepParallelEnv` (PettingZoo ``ParallelEnv``): every
  robot of the session driven from Python, one agent per robot.

Observations are the robot's sensor frame (a ``Dict`` space: ``contact``, ``distance``,
``vision``, ``touch``), actions its two wheel speeds in m/s (a ``Box``), rewards the session's
signals delivered to the robot at the next tick (the paper's end-of-chain reward, and any signal
posted to the session), ``reset(seed=…)`` a session reset under that seed. The same seed and the
same actions give the same observations, bit for bit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ..errors import MissingExtra, UsageError

try:
    import gymnasium
    import numpy as np
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as e:  # without the [gym] extra
    raise MissingExtra("swarmstep.gym", "gym", e.name or "gymnasium") from e

from ..protocol import Frame
from ._runner import EnvError, Runner

__all__ = [
    "EnvError",
    "SwarmstepEnv",
    "SwarmstepParallelEnv",
    "SwarmstepVectorEnv",
    "frame_space",
    "observation",
    "parallel_env",
    "wheel_space",
]

Obs = dict[str, np.ndarray]
RewardFn = Callable[[Frame], float]


def frame_space(n_colours: int) -> spaces.Dict:
    """The observation space of one robot: its sensor frame (docs/PROTOCOL.md, "One tick").

    ``contact`` (2: left, right), ``distance`` (2, in [0, 1]), ``vision`` (colours × 3 camera
    sectors, in [0, 1]) and ``touch`` (colours × 2 target sensors), colours in chain order."""
    return spaces.Dict(
        {
            "contact": spaces.MultiBinary(2),
            "distance": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
            "vision": spaces.Box(0.0, 1.0, shape=(n_colours, 3), dtype=np.float32),
            "touch": spaces.MultiBinary([n_colours, 2]),
        }
    )


def wheel_space(max_speed: float) -> spaces.Box:
    """The action space of one robot: (left, right) wheel speeds in m/s."""
    return spaces.Box(-max_speed, max_speed, shape=(2,), dtype=np.float32)


def observation(frame: Frame) -> Obs:
    """A frame as an observation of :func:`frame_space` (new arrays every call)."""
    return {
        "contact": np.array(frame.contact, dtype=np.int8),
        "distance": np.array(frame.distance, dtype=np.float32),
        "vision": np.array([c.vision for c in frame.colours], dtype=np.float32).reshape(-1, 3),
        "touch": np.array([c.touch for c in frame.colours], dtype=np.int8).reshape(-1, 2),
    }


def _info(frame: Frame) -> dict[str, Any]:
    return {"tick": frame.tick, "signals": list(frame.signals)}


def _signal(frame: Frame) -> float:
    return frame.signal


def _wheels(action: Any, space: spaces.Box, who: str) -> tuple[float, float]:
    """The action as two wheel speeds, each rounded to float32 and clipped to the space's bounds
    (float32 too): the same values as ``np.clip(np.float32 array, low, high)``, without numpy's
    per-call overhead, which dominates for a few scalars (a PettingZoo step clips every agent's)."""
    if type(action) is np.ndarray and action.dtype == np.float32 and action.shape == (2,):
        left, right = action.tolist()
    else:
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != (2,):
            raise UsageError(f"the action of {who} must be two finite wheel speeds, got {action!r}")
        left, right = a.tolist()
    if not (math.isfinite(left) and math.isfinite(right)):
        raise UsageError(f"the action of {who} must be two finite wheel speeds, got {action!r}")
    low, high = space.low.tolist(), space.high.tolist()
    return min(max(left, low[0]), high[0]), min(max(right, low[1]), high[1])


class _SessionEnv:
    """What both environments share: the runner, the render mode, the reward function."""

    metadata: dict[str, Any]
    runner: Runner
    render_mode: str | None
    reward_fn: RewardFn

    def _open(
        self,
        preset: str | None,
        config: Mapping[str, Any] | None,
        render_mode: str | None,
        reward: RewardFn | None,
        **runner: Any,
    ) -> Runner:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UsageError(f"render_mode {render_mode!r}: this environment renders only 'ansi'")
        self.render_mode = render_mode
        self.reward_fn = reward or _signal
        self.runner = Runner(preset=preset if config is None else None, config=config, **runner)
        return self.runner

    @property
    def session_id(self) -> str | None:
        """The session this environment drives (created at the first reset)."""
        return self.runner.session_id

    def render(self) -> str | None:
        """``ansi``: the tick, the rewards, the active colour and every robot's pose."""
        if self.render_mode != "ansi":
            return None
        if self.runner.session_id is None:
            return "(not reset yet)"
        w = self.runner.client.world(self.runner.session_id)
        robots = "  ".join(
            f"{r.id} ({r.x:.3f}, {r.y:.3f}) heading {r.heading:.3f}" for r in w.robots
        )
        return f"tick {w.tick}  rewards {w.rewards}  active {w.active_colour}  {robots}\n"


class SwarmstepEnv(_SessionEnv, gymnasium.Env[dict[str, Any], np.ndarray]):
    """One robot of a swarmstep session as a Gymnasium environment.

    ``robot`` (default: the scenario's first) is driven by the actions; the other robots keep
    the session's own (local) brains. Each ``step`` is one tick (one robot step of the paper,
    ``timing.step_seconds`` of simulated time). ``reward`` maps the next frame to the reward
    (default: the sum of its signals). ``max_steps`` truncates an episode (``gymnasium.make``
    sets 1000 through its TimeLimit). The episode never terminates: the task is continuing.

    ``server``/``connect``: a running ``swarmstep serve`` and its Zenoh endpoint; without them
    the environment starts ``swarmstep serve`` (``binary``, ``$SWARMSTEP_BIN`` or PATH) on free
    loopback ports and stops it on ``close()``.
    """

    metadata: dict[str, Any] = {"render_modes": ["ansi"], "render_fps": 1}

    def __init__(
        self,
        preset: str | None = "paper-sim1",
        *,
        config: Mapping[str, Any] | None = None,
        robot: str | None = None,
        seed: int | None = None,
        server: str | None = None,
        binary: str | None = None,
        connect: str | Sequence[str] | None = None,
        token: str | None = None,
        max_steps: int | None = None,
        reward: RewardFn | None = None,
        render_mode: str | None = None,
        timeout_ms: int = 60_000,
        frame_timeout: float = 60.0,
    ) -> None:
        probe = self._open(
            preset,
            config,
            render_mode,
            reward,
            driven=None,
            seed=seed,
            server=server,
            binary=binary,
            connect=connect,
            token=token,
            timeout_ms=timeout_ms,
            frame_timeout=frame_timeout,
        )
        self.robot = robot if robot is not None else probe.robots[0]
        probe.drive_only(self.robot)
        self.observation_space = frame_space(len(probe.colours))
        self._wheel_space = wheel_space(probe.max_speed)
        self.action_space = self._wheel_space
        self.max_steps = max_steps
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        super().reset(seed=seed)
        frames = self.runner.reset(seed)
        self._steps = 0
        frame = frames[self.robot]
        return observation(frame), _info(frame)

    def step(self, action: Any) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        self.send(action)
        return self.receive()

    def send(self, action: Any) -> None:
        """The first half of :meth:`step` (for :class:`SwarmstepVectorEnv`): the action goes out,
        and the session computes the next tick meanwhile."""
        wheels = _wheels(action, self._wheel_space, self.robot)
        self.runner.send({self.robot: wheels})
        self._steps += 1

    def receive(self) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        """The second half of :meth:`step`: what the tick :meth:`send` moved to shows."""
        frame = self.runner.receive()[self.robot]
        truncated = self.max_steps is not None and self._steps >= self.max_steps
        return observation(frame), float(self.reward_fn(frame)), False, truncated, _info(frame)

    def close(self) -> None:
        self.runner.close()
        super().close()


class SwarmstepParallelEnv(_SessionEnv, ParallelEnv[str, Obs, np.ndarray]):  # type: ignore[misc]
    """Every robot of a swarmstep session as a PettingZoo ``ParallelEnv``, one agent each.

    All robots are remote brains driven by the actions, in lockstep: a ``step`` answers one tick
    for every agent. ``max_cycles`` truncates an episode (default 1000 ticks); it never
    terminates. Other arguments as :class:`SwarmstepEnv`."""

    metadata: dict[str, Any] = {
        "name": "swarmstep_v0",
        "render_modes": ["ansi"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        preset: str | None = "paper-sim1",
        *,
        config: Mapping[str, Any] | None = None,
        seed: int | None = None,
        server: str | None = None,
        binary: str | None = None,
        connect: str | Sequence[str] | None = None,
        token: str | None = None,
        max_cycles: int = 1000,
        reward: RewardFn | None = None,
        render_mode: str | None = None,
        timeout_ms: int = 60_000,
        frame_timeout: float = 60.0,
    ) -> None:
        self._open(
            preset,
            config,
            render_mode,
            reward,
            driven=None,
            seed=seed,
            server=server,
            binary=binary,
            connect=connect,
            token=token,
            timeout_ms=timeout_ms,
            frame_timeout=frame_timeout,
        )
        self.possible_agents = list(self.runner.robots)
        self.agents: list[str] = []
        self.max_cycles = max_cycles
        self._obs_space = frame_space(len(self.runner.colours))
        self._act_space = wheel_space(self.runner.max_speed)
        self._cycles = 0

    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._act_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Obs], dict[str, dict[str, Any]]]:
        frames = self.runner.reset(seed)
        self.agents = list(self.possible_agents)
        self._cycles = 0
        return (
            {a: observation(frames[a]) for a in self.agents},
            {a: _info(frames[a]) for a in self.agents},
        )

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, Obs],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        if not self.agents:
            raise EnvError("the episode is over: reset the environment")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise UsageError(f"no action for {', '.join(missing)}")
        wheels = {a: _wheels(actions[a], self._act_space, a) for a in self.agents}
        frames = self.runner.step(wheels)
        self._cycles += 1
        truncated = self._cycles >= self.max_cycles
        agents = self.agents
        obs = {a: observation(frames[a]) for a in agents}
        rewards = {a: float(self.reward_fn(frames[a])) for a in agents}
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, truncated)
        infos = {a: _info(frames[a]) for a in agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def close(self) -> None:
        self.runner.close()


def parallel_env(
    preset: str | None = "paper-sim1",
    server: str | None = None,
    binary: str | None = None,
    **kwargs: Any,
) -> SwarmstepParallelEnv:
    """Every robot of a ``preset`` session as a PettingZoo ``ParallelEnv`` (PettingZoo's naming
    convention); see :class:`SwarmstepParallelEnv`."""
    return SwarmstepParallelEnv(preset, server=server, binary=binary, **kwargs)


from .vector import SwarmstepVectorEnv  # noqa: E402 - it builds on the classes above


def _register() -> None:
    for preset in ("paper-sim1", "paper-sim2"):
        env_id = f"swarmstep/{preset}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="swarmstep.gym:SwarmstepEnv",
                kwargs={"preset": preset},
                max_episode_steps=1000,
            )


_register()
