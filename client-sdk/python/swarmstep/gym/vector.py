"""A Gymnasium vector environment of many swarmstep sessions stepped from one process.

:class:`SwarmstepVectorEnv` holds ``num_envs`` :class:`~swarmstep.gym.SwarmstepEnv` (one session
each, on one server) and steps them in two sweeps: every environment's action goes out first,
then every environment's next frames are read. So the sessions compute their ticks at the same
time, on the server's threads, instead of one after the other as in Gymnasium's
``SyncVectorEnv``, and no worker process is needed (nor ``fork``). Each environment is the same
run as a :class:`SwarmstepEnv` alone under its seed and actions, bit for bit. Autoreset is
Gymnasium's ``NEXT_STEP`` mode: the step after an episode's truncation resets that environment.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from copy import deepcopy
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from ..errors import UsageError
from ..local import LocalServer
from . import SwarmstepEnv


class SwarmstepVectorEnv(VectorEnv[Any, Any, Any]):
    """``num_envs`` sessions of ``preset`` (or ``config``), one robot of each driven by the
    batched actions, as a ``gymnasium.vector.VectorEnv``.

    ``reset(seed=N)`` gives environment ``i`` the seed ``N + i`` (a list gives one seed each).
    ``max_steps`` truncates each episode (default 1000, as ``gymnasium.make`` does); the next
    ``step`` resets that environment (``NEXT_STEP`` autoreset). ``server``/``connect``: a running
    ``swarmstep serve`` and its Zenoh endpoint; without them one ``swarmstep serve`` is started
    (``binary``, ``$SWARMSTEP_BIN`` or PATH) for all the sessions and stopped on ``close()``.
    ``copy`` (as Gymnasium's ``SyncVectorEnv``): return a copy of the batched observations,
    else the one buffer that every step overwrites. Other arguments as :class:`SwarmstepEnv`.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        preset: str | None = "paper-sim1",
        num_envs: int = 8,
        *,
        config: Mapping[str, Any] | None = None,
        robot: str | None = None,
        server: str | None = None,
        binary: str | None = None,
        connect: str | Sequence[str] | None = None,
        token: str | None = None,
        max_steps: int | None = 1000,
        copy: bool = True,
        timeout_ms: int = 60_000,
        frame_timeout: float = 60.0,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise UsageError(f"num_envs: a whole number >= 1 is wanted, got {num_envs!r}")
        self._local: LocalServer | None = None
        if server is None:
            self._local = LocalServer(binary).start()
            server, connect = self._local.url, self._local.zenoh
        self.envs: list[SwarmstepEnv] = []
        try:
            for _ in range(num_envs):
                self.envs.append(
                    SwarmstepEnv(
                        preset,
                        config=config,
                        robot=robot,
                        server=server,
                        connect=connect,
                        token=token,
                        max_steps=max_steps,
                        timeout_ms=timeout_ms,
                        frame_timeout=frame_timeout,
                    )
                )
        except BaseException:
            self.close()
            raise
        self.num_envs = num_envs
        self.copy = copy
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._observations: Any = create_empty_array(self.single_observation_space, num_envs)
        self._rewards = np.zeros(num_envs, dtype=np.float64)
        self._terminations = np.zeros(num_envs, dtype=np.bool_)
        self._truncations = np.zeros(num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if seed is None or isinstance(seed, int):
            seeds: list[int | None] = [
                None if seed is None else seed + i for i in range(self.num_envs)
            ]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise UsageError(f"seed: {self.num_envs} seeds are wanted, got {len(seeds)}")
        infos: dict[str, Any] = {}
        obs = []
        for i, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            o, info = env.reset(seed=s)
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, obs, self._observations)
        self._autoreset[:] = False
        return self._batch(), infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        stepping = {i for i in range(self.num_envs) if not self._autoreset[i]}
        for i, action in enumerate(iterate(self.action_space, actions)):
            if not self._autoreset[i]:
                self.envs[i].send(action)
        results: list[tuple[Any, dict[str, Any]]] = []
        for i, env in enumerate(self.envs):
            if i in stepping:
                o, r, term, trunc, info = env.receive()
                self._rewards[i], self._terminations[i], self._truncations[i] = r, term, trunc
            else:
                o, info = env.reset()
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
            results.append((o, info))
        infos: dict[str, Any] = {}
        for i, (_, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(
            self.single_observation_space, [o for o, _ in results], self._observations
        )
        self._autoreset = np.logical_or(self._terminations, self._truncations)
        return (
            self._batch(),
            self._rewards.copy(),
            self._terminations.copy(),
            self._truncations.copy(),
            infos,
        )

    def _batch(self) -> Any:
        return deepcopy(self._observations) if self.copy else self._observations

    @property
    def session_ids(self) -> list[str | None]:
        """Each environment's session."""
        return [env.session_id for env in self.envs]

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
        self.envs = []
        if self._local is not None:
            self._local.stop()
            self._local = None
