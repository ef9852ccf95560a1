"""A batch of environments stepped together, with auto-reset that keeps the true next obs."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.envs.types import Transition


@struct.dataclass
class EnvState:
    inner: object           # batched brax State, leaves [num_envs, ...]
    t: jax.Array            # [num_envs] int32, steps taken in the current episode
    ep_return: jax.Array    # [num_envs] float32, ground-truth return of the current episode

    @property
    def obs(self) -> jax.Array:
        return self.inner.obs


@struct.dataclass
class StepInfo:
    done: jax.Array             # [num_envs] bool, an episode ended at this step
    finished_return: jax.Array  # [num_envs] float32, its return where done, else 0


def _where(mask, a, b):
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y), a, b)


class BatchedEnv:
    """`num_envs` copies of a brax `Env`, vmapped, with a time limit and auto-reset.

    `step` returns the transition with the true `next_obs` and separate `terminated` /
    `truncated` flags, then replaces finished environments by fresh resets. The reset runs
    under a `lax.cond` on "any env done", so it costs nothing on steps where no episode ends.
    """

    def __init__(self, env, num_envs: int, episode_length: int):
        self.env = env
        self.num_envs = int(num_envs)
        self.episode_length = int(episode_length)
        self._reset = jax.vmap(env.reset)
        self._step = jax.vmap(env.step)

    @functools.cached_property
    def obs_size(self) -> int:
        # brax's `observation_size` runs an eager, op-by-op reset (tens of seconds for MJX
        # on a CPU); an abstract evaluation gives the same shape for free.
        return int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    @property
    def action_size(self) -> int:
        return int(self.env.action_size)

    def reset(self, key: jax.Array) -> EnvState:
        inner = self._reset(jax.random.split(key, self.num_envs))
        zeros = jnp.zeros((self.num_envs,))
        return EnvState(inner=inner, t=zeros.astype(jnp.int32), ep_return=zeros.astype(jnp.float32))

    def step(self, state: EnvState, action: jax.Array, key: jax.Array):
        """Steps every env once. Returns (next EnvState, Transition, StepInfo)."""
        nxt = self._step(state.inner, action)
        t = state.t + 1
        terminated = nxt.done > 0.5
        truncated = jnp.logical_and(t >= self.episode_length, ~terminated)
        done = terminated | truncated
        ep_return = state.ep_return + nxt.reward
        tr = Transition(obs=state.obs, action=action, reward=nxt.reward.astype(jnp.float32),
                        next_obs=nxt.obs, terminated=terminated, truncated=truncated)
        info = StepInfo(done=done, finished_return=jnp.where(done, ep_return, 0.0))
        stepped = EnvState(inner=nxt, t=t, ep_return=ep_return)

        def reset_done(s: EnvState) -> EnvState:
            fresh = self.reset(key)
            return _where(done, fresh, s)

        new_state = jax.lax.cond(jnp.any(done), reset_done, lambda s: s, stepped)
        return new_state, tr, info
