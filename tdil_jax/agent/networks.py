"""Actor, twin critic and discriminator networks (flax.linen), and the tanh-Gaussian policy."""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
PAIR_TRUNK = "MLP_0"   # the `PairDiscriminator`'s MLP: Flax's default name, kept for the param trees


class MLP(nn.Module):
    """ReLU MLP with a linear output layer; its Dense layers are named `layer_name(i)`.
    `layer_norm`: a LayerNorm between each hidden Dense and its ReLU (off: the plain MLP,
    param tree unchanged)."""

    hidden_sizes: Sequence[int]
    out_size: int
    layer_norm: bool = False

    @staticmethod
    def layer_name(i: int) -> str:
        return f"Dense_{i}"   # Flax's own default name, so param trees (and checkpoints) are unchanged

    @nn.compact
    def __call__(self, x):
        for i, h in enumerate(self.hidden_sizes):
            x = nn.Dense(h, name=self.layer_name(i))(x)
            if self.layer_norm:
                x = nn.LayerNorm(name=f"LayerNorm_{i}")(x)
            x = nn.relu(x)
        return nn.Dense(self.out_size, name=self.layer_name(len(self.hidden_sizes)))(x)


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
    """Two independent Q(s, a) MLPs; returns [..., 2]. `layer_norm`: LayerNorm in their hidden
    layers (`Config.critic_layer_norm`)."""

    hidden_sizes: Sequence[int]
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        q1 = MLP(self.hidden_sizes, 1, self.layer_norm)(x)
        q2 = MLP(self.hidden_sizes, 1, self.layer_norm)(x)
        return jnp.concatenate([q1, q2], axis=-1)


class PairLayers(NamedTuple):
    """A `PairDiscriminator`'s Dense layers, the first one's kernel split by input: the first
    layer is W [x; y] + b = W_x x + W_y y + b (the reward's split paths, docs/DESIGN.md §3)."""

    w_x: jax.Array       # [d_x, H] the first layer's rows that multiply x
    w_y: jax.Array       # [d_y, H] ... and y
    b: jax.Array         # [H] its bias
    hidden: tuple        # the later hidden layers, {"kernel", "bias"} each
    out: dict            # the output layer, {"kernel" [H, K], "bias" [K]}


class PairDiscriminator(nn.Module):
    """Logit of a discriminator on the concatenation of two inputs: D(x, y) = sigmoid(logit).

    The transition discriminator uses (s_i, s_j); the GAIL discriminator uses (s, a).
    With `num_heads` K the output layer has K logits ([..., K]) over one shared trunk: the
    multi-step discriminators D^(k), one head per k (docs/MULTISTEP.md). `layers` reads the
    trunk's layers from a param tree.
    """

    hidden_sizes: Sequence[int]
    num_heads: Optional[int] = None

    @nn.compact
    def __call__(self, x, y):
        out = MLP(self.hidden_sizes, self.num_heads or 1, name=PAIR_TRUNK)(jnp.concatenate([x, y], axis=-1))
        return out if self.num_heads else out[..., 0]

    @staticmethod
    def layers(params, x_size: int) -> PairLayers:
        """The Dense layers of a param tree of this module, for an x of `x_size` features."""
        trunk = params["params"][PAIR_TRUNK]
        dense = [trunk[MLP.layer_name(i)] for i in range(len(trunk))]
        w0 = dense[0]["kernel"]
        return PairLayers(w_x=w0[:x_size], w_y=w0[x_size:], b=dense[0]["bias"], hidden=tuple(dense[1:-1]),
                          out=dense[-1])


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
