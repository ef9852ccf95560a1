"""Shared data types."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One environment step, batched along leading axes.

    `next_obs` is the true observation after the step, also at episode ends (never the
    auto-reset observation). `terminated` (the task ended: do not bootstrap) and
    `truncated` (the time limit cut the episode: do bootstrap) are kept apart. `reward`
    is the environment's ground-truth reward; imitation learners relabel it.
    """

    obs: jax.Array          # [..., obs_size] float32
    action: jax.Array       # [..., action_size] float32, in [-1, 1]
    reward: jax.Array       # [...] float32
    next_obs: jax.Array     # [..., obs_size] float32
    terminated: jax.Array   # [...] bool
    truncated: jax.Array    # [...] bool


@struct.dataclass
class ExpertData:
    """The demo on the device, flattened over its episodes."""

    obs: jax.Array          # [N, obs]
    action: jax.Array       # [N, act]
    next_obs: jax.Array     # [N, obs]   s^e_1..s^e_T: also TDIL's reward reference set
    terminated: jax.Array   # [N] bool


def expert_data(demo) -> ExpertData:
    """A loaded `tdil_jax.demos.Demo` as device arrays."""
    return ExpertData(obs=jnp.asarray(demo.obs), action=jnp.asarray(demo.action),
                      next_obs=jnp.asarray(demo.next_obs), terminated=jnp.asarray(demo.terminated))


def expert_indices(expert: ExpertData, key, batch_size: int) -> jax.Array:
    """Uniform indices into the demo's transitions."""
    return jax.random.randint(key, (batch_size,), 0, expert.obs.shape[0])


def expert_batch(expert: ExpertData, idx) -> Transition:
    """The demo's transitions at `idx` (reward zero: learners relabel it)."""
    n = idx.shape[0]
    return Transition(obs=expert.obs[idx], action=expert.action[idx], reward=jnp.zeros((n,)),
                      next_obs=expert.next_obs[idx], terminated=expert.terminated[idx],
                      truncated=jnp.zeros((n,), bool))


def sample_expert(expert: ExpertData, key, batch_size: int) -> Transition:
    """A uniform batch of expert transitions."""
    return expert_batch(expert, expert_indices(expert, key, batch_size))
