"""The Gymnasium environments `QuadHover-v0` and `QuadPosition-v0` (SPEC §6), registered on import.

    import gymnasium, training.tasks
    env = gymnasium.make("QuadPosition-v0", reward="type2")           # or "type1"
    env = gymnasium.make("QuadHover-v0", layout="spec15+prev_action",
                         noise={"attitude_sigma_rad": 0.003, "latency_ticks": 1})

Keyword arguments are `TaskConfig` fields (training.task_config), or `config=TaskConfig(...)`;
the resolved configuration is `env.unwrapped.config`. One vehicle is a `Fleet` of one,
so this env and `training.vector.QuadVectorEnv` share every line of the task.
Episodes end by termination (attitude, geofence, floor) or by truncation at
`episode_steps`; the env truncates itself (no TimeLimit wrapper).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from training.fleet import Fleet
from training.task_config import Task, TaskConfig


def resolve_config(task: Task | str, config: TaskConfig | None, overrides: dict[str, Any]) -> TaskConfig:
    """SPEC §6 defaults for `task`, or `config`, with `overrides` applied."""
    task = Task(task)
    if config is None:
        return TaskConfig.for_task(task, **overrides)
    config = dataclasses.replace(config, **overrides)
    if config.task is not task:
        raise ValueError(f"this environment is the {task.value} task; config.task is {config.task.value}")
    return config


def spaces(fleet: Fleet) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation space, action space) of one vehicle."""
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(fleet.spec.dim,), dtype=np.float32)
    return obs, gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)


TRAIL_TICKS = 100
"""How many past positions a rendered frame draws."""


class QuadEnv(gym.Env):
    """One vehicle on the hover or the position task."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, task: Task | str = Task.POSITION, config: TaskConfig | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: must be None or one of "
                             f"{', '.join(self.metadata['render_modes'])}")
        self.config = resolve_config(task, config, overrides)
        self.fleet = Fleet(self.config, 1)
        self.observation_space, self.action_space = spaces(self.fleet)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.control_period_s)}
        self._seeded_rng = None
        self._trail: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        rngs = None
        if rng is not self._seeded_rng:     # a new generator: derive the noise stream from it
            self._seeded_rng = rng
            rngs = [(rng, rng.spawn(1)[0])]
        self.fleet.reset([0], rngs)
        self._trail = [self.fleet.state[0, :3].copy()]
        return self.fleet.observe()[0], {"randomisation": dict(self.fleet.draws[0])}

    def step(self, action):
        r, terminated, truncated = self.fleet.step(np.asarray(action, dtype=float).reshape(1, 4))
        info = {"target": self.fleet.target[0].copy()}
        if self.render_mode is not None:
            self._trail = [*self._trail[-TRAIL_TICKS + 1:], self.fleet.state[0, :3].copy()]
        return self.fleet.observe()[0], float(r[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self) -> np.ndarray | None:
        """render_mode "rgb_array": the vehicle from above and from the side (training.render),
        uint8 [240, 480, 3]; None without a render mode."""
        if self.render_mode is None:
            return None
        from training.render import render_frame

        return render_frame(self.fleet.state[0], self.fleet.target[0], self.fleet.models[0].vehicle.arm_m,
                            np.array(self._trail))

    @property
    def state(self) -> np.ndarray:
        """The simulator state of the vehicle [dim] (a copy; layout in sim.state)."""
        return self.fleet.state[0].copy()


def register() -> None:
    """Register both tasks (single and vector entry points); safe to call twice."""
    for env_id, task in (("QuadHover-v0", "hover"), ("QuadPosition-v0", "position")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="training.tasks:QuadEnv",
                         vector_entry_point="training.vector:QuadVectorEnv", kwargs={"task": task})


register()
