"""Cheap environments with known answers, for tests and quick runs of the code path.

Each implements brax's `Env` interface (reset/step on `brax.envs.base.State`) so the same
batched wrapper and trainers run on them. `pipeline_state` carries `(qpos, qvel)` so a
demo's initial simulator state can be recorded and replayed as for MJX environments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


class _ProbeBase(Env):
    obs_dim = 1
    act_dim = 1

    @property
    def observation_size(self) -> int:
        return self.obs_dim

    @property
    def action_size(self) -> int:
        return self.act_dim

    @property
    def backend(self) -> str:
        return "probe"

    def _state(self, qpos, qvel, obs, reward, done) -> State:
        return State(pipeline_state=(qpos, qvel), obs=obs, reward=jnp.asarray(reward, jnp.float32),
                     done=jnp.asarray(done, jnp.float32), metrics={}, info={})

    def pipeline_init(self, qpos, qvel):
        return (jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))

    def reset_to(self, qpos, qvel) -> State:
        qpos, qvel = self.pipeline_init(qpos, qvel)
        return self._state(qpos, qvel, self._obs(qpos, qvel), 0.0, 0.0)


class _OneStateProbe(_ProbeBase):
    """A probe with a single state (obs 1): subclasses set `terminates` and `_reward(action)`."""

    terminates: bool

    def _obs(self, qpos, qvel):
        return jnp.ones((1,), jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        return self.reset_to(jnp.zeros((1,)), jnp.zeros((0,)))

    def step(self, state: State, action: jax.Array) -> State:
        qpos, qvel = state.pipeline_state
        return self._state(qpos, qvel, self._obs(qpos, qvel), self._reward(action), float(self.terminates))


class ProbeConst(_OneStateProbe):
    """One step per episode, reward 1, then terminated: Q(s, a) = 1 for every a."""

    terminates = True

    def _reward(self, action):
        return 1.0


class ProbeDiscount(_OneStateProbe):
    """Never terminates, reward 1 every step: Q = 1 / (1 - gamma), also across truncations."""

    terminates = False

    def _reward(self, action):
        return 1.0


class ProbeAction(_OneStateProbe):
    """One step per episode, reward 1 - (a - 0.5)^2, then terminated: best action 0.5, Q* = 1."""

    terminates = True

    def _reward(self, action):
        return 1.0 - jnp.sum((action - 0.5) ** 2)


class PointMass(_ProbeBase):
    """A point in the plane moved by its action toward a goal at (1, 1).

    obs = position (2), action = velocity command in [-1, 1]^2, x' = x + 0.1 a,
    reward = -|x' - goal|. Starts uniformly within `reset_noise_scale` (0.5) of (-0.5, -0.5),
    i.e. in [-1, 0]^2. Never terminates.
    """

    obs_dim = 2
    act_dim = 2
    goal = (1.0, 1.0)

    def __init__(self, reset_noise_scale: float = 0.5):
        self.reset_noise_scale = float(reset_noise_scale)

    def _obs(self, qpos, qvel):
        return qpos

    def reset(self, rng: jax.Array) -> State:
        s = self.reset_noise_scale
        qpos = jax.random.uniform(rng, (2,), minval=-0.5 - s, maxval=-0.5 + s)
        return self.reset_to(qpos, jnp.zeros((0,)))

    def step(self, state: State, action: jax.Array) -> State:
        qpos, qvel = state.pipeline_state
        qpos = qpos + 0.1 * jnp.clip(action, -1.0, 1.0)
        r = -jnp.linalg.norm(qpos - jnp.asarray(self.goal))
        return self._state(qpos, qvel, self._obs(qpos, qvel), r, 0.0)
