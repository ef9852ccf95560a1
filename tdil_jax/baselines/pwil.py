"""PWIL: Primal Wasserstein Imitation Learning (Dadashi et al., ICLR 2021), on SAC.

The demo's D (state, action) pairs are atoms of weight 1/D; each agent step of an episode of
length T carries weight 1/T. Online, each new agent pair is coupled greedily to its nearest
expert atoms that still hold weight (distances in the demo-standardised space), taking
from them until its own 1/T is spent; the cost c is the weight-times-distance moved and
the reward is r = scale * exp(-sharpness * T * c / sqrt(dim)), the PWIL paper's reward with
its defaults scale = sharpness = 5. The atoms' remaining weights are per environment and
are restored when that environment's episode ends.

The reward depends on the episode so far, so it is computed when the transition is made
and written into the replay buffer in place of the environment's reward (the buffer never
holds the ground truth); SAC then learns from the buffer as usual.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.config import algorithms
from tdil_jax.agent.trainer import Trainer, build_trainer, make_base, sac_update
from tdil_jax.envs.types import Transition


@struct.dataclass
class PWILState:
    atoms: jax.Array       # [D, dim] standardised expert (s, a)
    mean: jax.Array        # [dim]
    scale: jax.Array       # [dim] 1 / std of the demo, 1 where the std is 0
    remaining: jax.Array   # [num_envs, D] weight each atom still holds in each env's episode


def standardiser(demo_obs, demo_action):
    x = jnp.concatenate([demo_obs, demo_action], axis=-1)
    std = jnp.std(x, axis=0)
    return jnp.mean(x, axis=0), jnp.where(std > 1e-6, 1.0 / std, 1.0)


def greedy_coupling(remaining, dist, weight):
    """Moves `weight` from one agent pair onto the nearest atoms still holding weight.

    remaining [D], dist [D], weight scalar -> (cost, new remaining). The greedy rule (take
    from the nearest non-empty atom, then the next) as one sort and a cumulative sum."""
    order = jnp.argsort(dist)
    rem = remaining[order]
    before = jnp.cumsum(rem) - rem                 # weight held by nearer atoms
    take = jnp.clip(weight - before, 0.0, rem)
    cost = jnp.sum(take * dist[order])
    return cost, remaining.at[order].add(-take)


def pwil_reward(state: PWILState, obs, action, episode_length: int, scale, sharpness):
    """Rewards [E] for one step of E environments, and the atoms' new remaining weights."""
    x = (jnp.concatenate([obs, action], axis=-1) - state.mean) * state.scale
    dist = jnp.sqrt(jnp.sum((x[:, None, :] - state.atoms[None]) ** 2, axis=-1) + 1e-12)   # [E, D]
    cost, remaining = jax.vmap(greedy_coupling, in_axes=(0, 0, None))(
        state.remaining, dist, 1.0 / episode_length)
    dim = state.atoms.shape[-1]
    reward = scale * jnp.exp(-sharpness * episode_length * cost / jnp.sqrt(dim))
    return reward, remaining


def make_pwil_trainer(cfg, demo, env=None) -> Trainer:
    env, benv, sac = make_base(cfg, env)
    obs, action = jnp.asarray(demo.obs), jnp.asarray(demo.action)
    mean, scale = standardiser(obs, action)
    atoms = (jnp.concatenate([obs, action], axis=-1) - mean) * scale
    full = jnp.full((atoms.shape[0],), 1.0 / atoms.shape[0])
    T = cfg.episode_length

    def init_extra(key):
        return PWILState(atoms=atoms, mean=mean, scale=scale,
                         remaining=jnp.broadcast_to(full, (cfg.num_envs, atoms.shape[0])))

    def on_transition(p: PWILState, tr: Transition, hp):
        reward, remaining = pwil_reward(p, tr.obs, tr.action, T, hp["pwil_scale"], hp["pwil_sharpness"])
        done = tr.terminated | tr.truncated
        remaining = jnp.where(done[:, None], full[None], remaining)   # a new episode starts
        return p.replace(remaining=remaining), tr.replace(reward=reward)

    return build_trainer(cfg, env, benv, sac, sac_update(sac, cfg.batch_size), "pwil", init_extra=init_extra,
                         on_transition=on_transition)


algorithms.register(algorithms.Algorithm("pwil", make_pwil_trainer, learner="pwil", plot_keys=("train/return",)))
