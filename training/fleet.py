"""N vehicles flying one task of SPEC §6, as arrays: the semantics both Gymnasium adapters share.

`training.tasks` (one vehicle) and `training.vector` (N at once) are thin wrappers of a
`Fleet`; one vehicle is a fleet of one, so the two cannot drift apart.

Per tick: a ∈ [−1, 1]⁴ → Ω linearly over the actuator's range → `sim.dynamics.step`
(RK4, command held) → reward on the new state with Δa = a_t − a_{t−1} → termination
(attitude, geofence, floor) and truncation (episode length) → a new target every
`target_period_steps` (position task) → the measurement chain (`training.measurement`).

The hover task is a gyro test rig: the vehicle rotates about its centre of mass, which
the rig holds at `hover_position_m`. After every step the position is put back and the
body velocity zeroed, so gravity and thrust move nothing; the rotational equations do
not depend on position or velocity (no effect of §5 couples them into a torque, except
ground effect, negligible 1 m above the floor over one step), so the attitude motion is
that of a rig with a frictionless ball joint at the centre of mass.
"""

from __future__ import annotations

import numpy as np

from policy.observation import ObservationBuilder, action_to_command, layout
from sim import rotations
from sim.dynamics import Model, full_state, step
from sim.state import MOTOR, POS, QUAT, VEL, initial_state
from sim.vehicle import Vehicle, bundled_vehicle, load_vehicle
from training.faults import EpisodeFaults
from training.measurement import NOISE_BLOCK, Sensing
from training.randomisation import ModelBank, compiled, delay_slots, sample_vehicle
from training.rewards import base_action, reward
from training.task_config import FloorContact, Task, TaskConfig

Rngs = tuple[np.random.Generator, np.random.Generator]
"""A vehicle's two streams: (episode draws, measurement noise)."""


def vehicle_rngs(seed: int | None) -> Rngs:
    """The streams of a vehicle seeded with `seed`, as Gymnasium seeds `Env.np_random`."""
    episode = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    return episode, episode.spawn(1)[0]


def shaping(config: TaskConfig, target: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """γ Φ(s') − Φ(s), Φ = −shaping_m ‖target − position‖ (TaskConfig.shaping_m) [N]."""
    k, gamma = config.shaping_m, config.shaping_gamma
    return k * (np.linalg.norm(target - before, axis=1) - gamma * np.linalg.norm(target - after, axis=1))


class Fleet:
    """The state of N vehicles on one task; `reset` some of them, `step` all of them."""

    delay_slots: int = 0
    """Past commands in the state (motor_delay): those of the longest delay a draw can give."""

    def __init__(self, config: TaskConfig, n: int):
        self.config, self.n = config, n
        self.vehicle: Vehicle = load_vehicle(config.vehicle or bundled_vehicle("thesis"))
        self.spec = layout(config.layout)
        self.hover = config.task is Task.HOVER
        self.dt = config.control_period_s
        act = self.vehicle.actuator
        self.cmd_low, self.cmd_high = float(act.min), float(act.max)
        self.a_base = base_action(self.vehicle)
        self.rand = config.randomisation
        self.delay_slots = delay_slots(self.vehicle, self.rand, self.dt)
        structure = self.compile(sample_vehicle(self.vehicle, self.rand, np.random.default_rng(0))[0])
        self.models: list[Model] = [structure] * n
        self.bank = ModelBank(self.models) if self.rand.enabled and n > 1 else None
        self.draws: list[dict] = [{} for _ in range(n)]
        self.state = np.zeros((n, structure.dim))
        self.target = np.zeros((n, 3))
        self.tick = np.zeros(n, dtype=int)
        self.prev_action = np.zeros((n, 4))
        self.observer = ObservationBuilder(
            self.spec, self.dt, n, integral_limit_m_s=config.integral_limit_m_s,
            integral_radius_m=config.integral_radius_m, delta_limit_m=config.delta_limit_m,
            target_trim=config.target_trim)
        """The observation and its state (trim offset, integral), as the runtime builds them."""
        self.episode_return = np.zeros(n)
        self.rngs: list[Rngs | None] = [None] * n
        predictor = self.vehicle if config.estimator_prediction == "vehicle" else None
        self.sensing = Sensing(n, config.noise, config.estimated_velocities, config.velocity_filter_tau_s,
                               self.dt, measure_position=not self.hover,
                               runtime_estimator=config.runtime_estimator,
                               extra_latency_max=config.faults.latency_ticks_max,
                               prediction_vehicle=predictor)
        self._kinematics = self.sensing.kinematics()
        self.faults = EpisodeFaults.none(n)
        """Each vehicle's episode faults (training.faults) and gust in progress."""
        self._fault_draws = np.zeros((n, NOISE_BLOCK, 5))
        self._fault_used = np.full(n, NOISE_BLOCK)
        self._fault_rngs: list[np.random.Generator | None] = [None] * n
        self._mass = np.full(n, self.vehicle.mass_kg)

    def compile(self, vehicle: Vehicle) -> Model:
        """A vehicle's Model at the control period (a motor_delay needs it), with the fleet's
        delay slots."""
        return compiled(vehicle, self.dt, self.delay_slots)

    # --- episodes ---------------------------------------------------------------------------

    def _draw_target(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        if self.hover:
            return np.array(c.hover_position_m, dtype=float)
        xy = rng.uniform(-c.target_xy_m, c.target_xy_m, size=2)
        return np.array([xy[0], xy[1], rng.uniform(*c.target_z_m)])

    def _initial_state(self, rng: np.random.Generator, model: Model) -> np.ndarray:
        c = self.config
        if self.hover:
            position = c.hover_position_m
        else:
            xy = rng.uniform(-c.start_xy_m, c.start_xy_m, size=2)
            position = (xy[0], xy[1], c.start_z_m)
        euler = rng.uniform(-c.initial_attitude_rad, c.initial_attitude_rad, size=3)
        rigid = initial_state(1, position=position, euler=tuple(euler))
        return full_state(model, rigid)[0]      # lagged motors and delayed commands start idle

    def reset(self, index, rngs: list[Rngs] | None = None) -> None:
        """Start new episodes for vehicles `index`; `rngs`: new streams for them (else continue)."""
        index = np.atleast_1d(np.asarray(index, dtype=int))
        if rngs is not None:
            for i, r in zip(index, rngs):
                self.rngs[i] = r
        for i in index:
            episode_rng = self.rngs[i][0]
            if self.rand.enabled:
                vehicle, self.draws[i] = sample_vehicle(self.vehicle, self.rand, episode_rng)
                self.models[i] = self.compile(vehicle)
                if self.bank is not None:
                    self.bank.set(i, self.models[i])
            self.state[i] = self._initial_state(episode_rng, self.models[i])
            self.target[i] = self._draw_target(episode_rng)
            if self.config.faults.enabled:
                self._start_faults(i, episode_rng)
        self.tick[index] = 0
        self.prev_action[index] = 0.0
        self.observer.reset(index)
        self.episode_return[index] = 0.0
        self.sensing.reset(index, self.state[index], [self.rngs[i][1] for i in index])
        self._kinematics = self.sensing.kinematics()

    def _start_faults(self, i: int, episode_rng: np.random.Generator) -> None:
        """Vehicle i's episode faults, drawn from its episode stream; its per-tick fault draws
        come from a stream of their own, spawned from it."""
        self.draws[i] = {**self.draws[i], **self.faults.draw(i, self.config.faults, episode_rng)}
        self.sensing.latency[i] = self.config.noise.latency_ticks + self.faults.latency_ticks[i]
        self.sensing.noise_scale[i] = self.faults.noise_scale[i]
        self._fault_rngs[i] = episode_rng.spawn(1)[0]
        self._fault_used[i] = NOISE_BLOCK
        self._mass[i] = self.models[i].vehicle.mass_kg

    def _tick_faults(self) -> tuple[np.ndarray, np.ndarray]:
        """This tick's lost poses [N] (bool) and gust velocities [N, 3] (world)."""
        for i in np.flatnonzero(self._fault_used >= NOISE_BLOCK):
            self._fault_draws[i] = self._fault_rngs[i].uniform(size=(NOISE_BLOCK, 5))
            self._fault_used[i] = 0
        u = self._fault_draws[np.arange(self.n), self._fault_used]
        self._fault_used += 1
        lost = u[:, 0] < self.faults.frame_loss
        return lost, self.faults.gusts(self.config.faults, self._mass, self.dt, u[:, 1:])

    # --- ticks ------------------------------------------------------------------------------

    def _integrate(self, command: np.ndarray) -> np.ndarray:
        c, t = self.config, self.tick * self.dt
        if self.bank is None:
            return step(self.models[0], self.state, command, self.dt, t=t, substeps=c.substeps)
        out = np.empty_like(self.state)
        for span, model in self.bank.chunks:
            out[span] = step(model, self.state[span], command[span], self.dt, t=t[span], substeps=c.substeps)
        return out

    def terminated(self, state: np.ndarray, euler: np.ndarray) -> np.ndarray:
        """SPEC §6 termination [N]: attitude, geofence, altitude (floor per `config.floor`)."""
        c = self.config
        x, y, z = state[:, 0], state[:, 1], state[:, 2]
        out = np.any(np.abs(euler) > c.attitude_limit_rad, axis=1)
        out |= (np.abs(x) > c.xy_limit_m) | (np.abs(y) > c.xy_limit_m) | (z < -c.altitude_limit_m)
        if c.floor is FloorContact.TERMINATE:
            out |= z >= 0.0
        return out

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every vehicle one control period; (reward, terminated, truncated), each [N]."""
        c = self.config
        action = np.clip(np.asarray(action, dtype=float).reshape(self.n, 4), -1.0, 1.0)
        previous_position = self.state[:, POS].copy()
        command = action_to_command(action, self.cmd_low, self.cmd_high)
        self.sensing.commands_sent(command)
        state = self._integrate(command)
        lost = None
        if c.faults.enabled:
            lost, gust = self._tick_faults()
            if not self.hover:                 # the gust's push over this tick, in the body frame
                state[:, VEL] += np.einsum("nji,nj->ni", rotations.rotation_matrix(state[:, QUAT]), gust)
        if self.hover:                                      # the rig holds the centre of mass
            state[:, POS] = c.hover_position_m
            state[:, VEL] = 0.0
        self.state = state
        self.tick += 1
        euler = rotations.to_euler(state[:, QUAT])
        r = reward(c.reward.params, self.target - state[:, POS], euler, action, self.prev_action, self.a_base)
        terminated = self.terminated(state, euler)
        truncated = (self.tick >= c.episode_steps) & ~terminated
        self.episode_return += r
        if c.smoothness > 0:
            r = r - c.smoothness * np.mean(np.square(action - self.prev_action), axis=1)
        self.prev_action = action
        if c.shaping_m > 0 and not self.hover:   # before a new target is drawn: Φ of one target
            r = r + shaping(c, self.target, previous_position, state[:, POS])
        if not self.hover:
            due = (self.tick % c.target_period_steps == 0) & ~(terminated | truncated)
            for i in np.flatnonzero(due):
                self.target[i] = self._draw_target(self.rngs[i][0])
        self.sensing.update(state, euler, lost)
        self._kinematics = self.sensing.kinematics()
        self.observer.advance(self._kinematics[0], self.target)
        return r, terminated, truncated

    def observe(self) -> np.ndarray:
        """Observations [N, D] in the configured layout (float32)."""
        pos, vel, euler, rates = self._kinematics
        return self.observer.observe(pos, vel, euler, rates, self.target, self.prev_action)

    def motor_state(self) -> np.ndarray | None:
        """Actual rotor speeds [N, 4] with motor lag, else None."""
        return self.state[:, MOTOR] if self.models[0].vehicle.effects.motor_lag is not None else None

