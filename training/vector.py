"""N vehicles at once: `QuadVectorEnv`, a `gymnasium.vector.VectorEnv` over one `Fleet`.

    env = QuadVectorEnv(1024, task="position", reward="type2")
    env = gymnasium.make_vec("QuadPosition-v0", num_envs=1024, reward="type2")  # the same
    obs, info = env.reset(seed=0)          # vehicle i seeded with seed + i, as SyncVectorEnv does
    obs, reward, terminated, truncated, info = env.step(actions)   # [N, D], [N], [N], [N]

Same semantics as N single `QuadEnv`s (same seeds → same numbers): each vehicle keeps its
own random streams, target timer and episode. Autoreset is Gymnasium's SAME_STEP mode:
a vehicle whose episode ended in this step is reset at once; `obs[i]` is then the first
observation of its new episode and `info["final_obs"][i]` the last of the old one (valid
where the mask `info["_final_obs"]` is true), with `info["episode_return"]`,
`info["episode_length"]` of the finished episodes (same mask). `reward`, `terminated`,
`truncated` always belong to the step just taken.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from training.fleet import Fleet, vehicle_rngs
from training.task_config import Task, TaskConfig
from training.tasks import resolve_config, spaces


class QuadVectorEnv(VectorEnv):
    """`num_envs` vehicles on one task, stepped through the batched simulator."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, task: Task | str = Task.POSITION, config: TaskConfig | None = None,
                 **overrides: Any):
        self.config = resolve_config(task, config, overrides)
        self.num_envs = int(num_envs)
        self.fleet = Fleet(self.config, self.num_envs)
        self.single_observation_space, self.single_action_space = spaces(self.fleet)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all = np.arange(self.num_envs)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every vehicle; seed: an int (vehicle i gets seed + i), one per vehicle, or None."""
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} vehicles")
        self.fleet.reset(self._all, [vehicle_rngs(s) for s in seeds])
        return self.fleet.observe(), {"randomisation": [dict(d) for d in self.fleet.draws]}

    def step(self, actions):
        reward, terminated, truncated = self.fleet.step(actions)
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():
            info["final_obs"] = self.fleet.observe()
            info["_final_obs"] = done
            info["episode_return"] = np.where(done, self.fleet.episode_return, 0.0)
            info["episode_length"] = np.where(done, self.fleet.tick, 0)
            self.fleet.reset(np.flatnonzero(done))
        return self.fleet.observe(), reward, terminated, truncated, info
