"""A device-resident FIFO replay buffer as pure functions over a pytree.

Layout: every insert writes one row per environment (`num_envs` rows, env e at offset e),
so the stream of rows is time-ordered per environment and the transition an environment
took one step before the one in slot p sits `stride` = `num_envs` slots earlier (mod
capacity), as long as that row has not been overwritten. `sample_k_step` relies on it. The
buffer records its stride at `init`, as static pytree metadata: it is no leaf, so the
checkpointed train state holds the same arrays as before.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.envs.types import Transition


@struct.dataclass
class BufferState:
    data: Transition     # leaves [capacity, ...]
    insert_pos: jax.Array  # int32, next slot to write
    size: jax.Array        # int32, filled slots (<= capacity)
    stride: int = struct.field(pytree_node=False)   # rows per insert (num_envs): static, not a leaf

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_size: int, action_size: int, num_envs: int) -> BufferState:
    """An empty buffer for inserts of `num_envs` rows, one per environment (the module doc)."""
    z = lambda *s: jnp.zeros((capacity, *s), jnp.float32)
    data = Transition(obs=z(obs_size), action=z(action_size), reward=z(), next_obs=z(obs_size),
                      terminated=jnp.zeros((capacity,), bool), truncated=jnp.zeros((capacity,), bool))
    return BufferState(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0), stride=int(num_envs))


def insert(buf: BufferState, batch: Transition) -> BufferState:
    """Writes a batch (leading axis n <= capacity) at the insert position, wrapping around."""
    n = batch.reward.shape[0]
    cap = buf.capacity
    idx = (buf.insert_pos + jnp.arange(n)) % cap
    data = jax.tree_util.tree_map(lambda d, x: d.at[idx].set(x.astype(d.dtype)), buf.data, batch)
    return buf.replace(data=data, insert_pos=(buf.insert_pos + n) % cap, size=jnp.minimum(buf.size + n, cap))


def sample(buf: BufferState, key: jax.Array, batch_size: int) -> Transition:
    """Uniform sample (with replacement) from the filled part of the buffer."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree_util.tree_map(lambda d: d[idx], buf.data)


class KStepPairs(NamedTuple):
    """Positives of the k-step transition discriminator D^(k) (docs/MULTISTEP.md)."""

    obs: jax.Array        # [B, obs] s_t: the obs of the chain's first transition
    next_obs: jax.Array   # [B, obs] s_{t+i}: the true next obs of its last transition
    steps: jax.Array      # [B] int32 i, 1 <= i <= k: transitions between the two
    start: jax.Array      # [B] int32 slot of the chain's first transition
    end: jax.Array        # [B] int32 slot of its last transition


def sample_k_step(buf: BufferState, key: jax.Array, batch_size: int, k: int) -> KStepPairs:
    """Pairs (s_t, s_{t+i}), 1 <= i <= k, of one episode of one environment.

    The last transition is uniform over the filled part (the indices `sample` draws from
    the same key) and i is uniform in 1..k. The chain walks back `buf.stride` slots a step
    (the same environment, see the module doc) and is cut short, i <- m, at the first
    earlier transition m that ended an episode (terminated or truncated: the row after it
    starts from a reset) or is not in the buffer (older than the oldest row, or
    overwritten). A pair therefore never spans an auto-reset, two environments or the
    buffer's wrap-around; near those it is shorter, never dropped."""
    k_end, k_i = jax.random.split(key)
    cap = buf.capacity
    end = jax.random.randint(k_end, (batch_size,), 0, jnp.maximum(buf.size, 1))
    steps = jnp.ones((batch_size,), jnp.int32)
    if k > 1:
        want = jax.random.randint(k_i, (batch_size,), 1, k + 1)
        age = (buf.insert_pos - 1 - end) % cap                         # 0: the newest row
        m = jnp.arange(1, k, dtype=jnp.int32) * buf.stride             # [k-1] slots back
        prev = (end[:, None] - m[None, :]) % cap                       # [B, k-1]
        ended = buf.data.terminated[prev] | buf.data.truncated[prev]
        ok = (age[:, None] + m[None, :] < buf.size) & ~ended
        reach = 1 + jnp.sum(jnp.cumprod(ok.astype(jnp.int32), axis=1), axis=1)  # longest chain
        steps = jnp.minimum(want, reach).astype(jnp.int32)
    start = (end - (steps - 1) * buf.stride) % cap
    return KStepPairs(obs=buf.data.obs[start], next_obs=buf.data.next_obs[end], steps=steps,
                      start=start.astype(jnp.int32), end=end.astype(jnp.int32))
