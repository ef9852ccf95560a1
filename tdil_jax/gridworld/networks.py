"""The grid world's networks: policy and twin Q on the one-hot cell, and the multi-step
discriminators D^(k) (docs/MULTISTEP.md)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from tdil_jax.gridworld.config import AgentConfig
from tdil_jax.gridworld.layout import NUM_ACTIONS
from tdil_jax.agent.networks import PairDiscriminator


class CellMLP(nn.Module):
    """A ReLU MLP on a one-hot cell observation, its first layer read as a table row.

    Dense(one_hot(c)) = W[c] + b, so the first layer is an `nn.Embed` lookup: the same
    function as `tdil_jax.agent.networks.MLP` on the one-hot vector, without multiplying by the
    zeros. With no hidden layers it is a plain table [num_cells, out_size]."""

    num_cells: int
    hidden_sizes: Sequence[int]
    out_size: int

    @nn.compact
    def __call__(self, obs):
        cell = jnp.argmax(obs[..., : self.num_cells], axis=-1)
        sizes = tuple(self.hidden_sizes)
        if not sizes:
            return nn.Embed(self.num_cells, self.out_size)(cell)
        x = nn.relu(nn.Embed(self.num_cells, sizes[0])(cell))
        for h in sizes[1:]:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out_size)(x)


class TwinQ(nn.Module):
    """Two Q heads over the 4 moves: [..., 2, 4]."""

    num_cells: int
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs):
        return jnp.stack([CellMLP(self.num_cells, self.hidden_sizes, NUM_ACTIONS)(obs),
                          CellMLP(self.num_cells, self.hidden_sizes, NUM_ACTIONS)(obs)], axis=-2)


def multistep_network(cfg: AgentConfig):
    """(init(key, obs) -> params, logit(params, x, y) -> [..., K]) of the multi-step D^(k):
    one network with a head per k, or (`multistep_separate`) K networks whose params are
    stacked on a leading axis and applied with vmap. (None, None) without multistep_ks."""
    K = len(cfg.multistep_ks)
    if not K:
        return None, None
    hidden = tuple(cfg.multistep_hidden_sizes or cfg.disc_hidden_sizes)
    if not cfg.multistep_separate:
        net = PairDiscriminator(hidden, num_heads=K)
        return (lambda key, obs: net.init(key, obs, obs)), net.apply
    net = PairDiscriminator(hidden)

    def init(key, obs):
        return jax.vmap(lambda k: net.init(k, obs, obs))(jax.random.split(key, K))

    def logit(params, x, y):
        return jnp.moveaxis(jax.vmap(lambda p: net.apply(p, x, y))(params), 0, -1)

    return init, logit
