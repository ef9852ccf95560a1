"""Actor, twin critic and discriminator networks (flax.linen), and the tanh-Gaussian policy."""

from __future__ import annotations

from typing import Optional, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class MLP(nn.Module):
    """ReLU MLP with a linear output layer."""

    hidden_sizes: Sequence[int]
    out_size: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden_sizes:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out_size)(x)


class Actor(nn.Module):
    """Gaussian policy head: mean and log-std (clamped to [-20, 2]) of a pre-tanh action."""

    hidden_sizes: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden_sizes, 2 * self.action_size)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinCritic(nn.Module):
    """Two independent Q(s, a) MLPs; returns [..., 2]."""

    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        q1 = MLP(self.hidden_sizes, 1)(x)
        q2 = MLP(self.hidden_sizes, 1)(x)
        return jnp.concatenate([q1, q2], axis=-1)


class PairDiscriminator(nn.Module):
    """Logit of a discriminator on the concatenation of two inputs: D(x, y) = sigmoid(logit).

    The transition discriminator uses (s_i, s_j); the GAIL discriminator uses (s, a).
    With `num_heads` K the output layer has K logits ([..., K]) over one shared trunk: the
    multi-step discriminators D^(k), one head per k (docs/MULTISTEP.md).
    """

    hidden_sizes: Sequence[int]
    num_heads: Optional[int] = None

    @nn.compact
    def __call__(self, x, y):
        out = MLP(self.hidden_sizes, self.num_heads or 1)(jnp.concatenate([x, y], axis=-1))
        return out if self.num_heads else out[..., 0]


def sample_action(mean, log_std, key):
    """Reparameterised tanh-Gaussian sample and its log-probability (summed over dims)."""
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    logp_u = -0.5 * (((u - mean) / std) ** 2 + 2.0 * log_std + jnp.log(2.0 * jnp.pi))
    # log|d tanh(u)/du| = log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), numerically stable
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(logp_u - log_det, axis=-1)


def deterministic_action(mean):
    return jnp.tanh(mean)
