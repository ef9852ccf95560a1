"""A device-resident FIFO replay buffer as pure functions over a pytree."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.types import Transition


@struct.dataclass
class BufferState:
    data: Transition     # leaves [capacity, ...]
    insert_pos: jax.Array  # int32, next slot to write
    size: jax.Array        # int32, filled slots (<= capacity)

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_size: int, action_size: int) -> BufferState:
    z = lambda *s: jnp.zeros((capacity, *s), jnp.float32)
    data = Transition(obs=z(obs_size), action=z(action_size), reward=z(), next_obs=z(obs_size),
                      terminated=jnp.zeros((capacity,), bool), truncated=jnp.zeros((capacity,), bool))
    return BufferState(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0))


def insert(buf: BufferState, batch: Transition) -> BufferState:
    """Writes a batch (leading axis n <= capacity) at the insert position, wrapping around."""
    n = batch.reward.shape[0]
    cap = buf.capacity
    idx = (buf.insert_pos + jnp.arange(n)) % cap
    data = jax.tree_util.tree_map(lambda d, x: d.at[idx].set(x.astype(d.dtype)), buf.data, batch)
    return BufferState(data=data, insert_pos=(buf.insert_pos + n) % cap,
                       size=jnp.minimum(buf.size + n, cap))


def sample(buf: BufferState, key: jax.Array, batch_size: int) -> Transition:
    """Uniform sample (with replacement) from the filled part of the buffer."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree_util.tree_map(lambda d: d[idx], buf.data)
