"""Shared data types."""

from __future__ import annotations

import jax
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
