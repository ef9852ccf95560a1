"""Discrete SAC losses of the grid world (Christodoulou, 2019; docs/GRIDWORLD.md).

`make_losses` closes over the networks and returns pure functions of the parameters each
loss reads, the differentiated ones first (as Brax's `make_losses`). The policy is a
softmax over the 4 moves and the critic has twin Q heads [..., 2, 4], so every expectation
over actions is an exact sum. The discriminators' losses are the library's
(`tdil_jax.agent.discriminator`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp


class GridLosses(NamedTuple):
    """The losses of `make_losses`; each returns (loss, metrics)."""

    critic_loss: Callable    # (critic_params, target_critic_params, actor_params, alpha,
                             #  obs, action, reward, next_obs, gamma)
    actor_loss: Callable     # (actor_params, critic_params, alpha, obs, expert_obs,
                             #  expert_action, sac_weight, bc_weight)
    alpha_loss: Callable     # (log_alpha, entropy)


def make_losses(actor: nn.Module, critic: nn.Module, target_entropy: float) -> GridLosses:
    """The critic, actor (+BC) and temperature losses of discrete SAC.

    Args:
        actor: obs [..., d] -> logits [..., 4].
        critic: obs [..., d] -> Q [..., 2, 4] (twin heads).
        target_entropy: H_target of the temperature loss.
    """

    def critic_loss(critic_params, target_critic_params, actor_params, alpha, obs, action, reward,
                    next_obs, gamma):
        """L_Q = 1/2 sum_i E[(Q_i(s, a) - y)^2], y = r + gamma sum_a' pi(a'|s') (min_i Qbar_i(s', a')
        - alpha log pi(a'|s')). The goal is absorbing and nothing terminates: every y bootstraps.
        `action` is one-hot [B, 4]."""
        logits_next = actor.apply(actor_params, next_obs)                      # [B, 4]
        pi_next, logp_next = jax.nn.softmax(logits_next), jax.nn.log_softmax(logits_next)
        q_next = jnp.min(critic.apply(target_critic_params, next_obs), axis=-2)  # [B, 4]
        v_next = jnp.sum(pi_next * (q_next - alpha * logp_next), axis=-1)
        y = jax.lax.stop_gradient(reward + gamma * v_next)                     # [B]
        q = jnp.sum(critic.apply(critic_params, obs) * action[:, None, :], axis=-1)  # [B, 2]
        loss = 0.5 * jnp.sum(jnp.mean((q - y[:, None]) ** 2, axis=0))
        return loss, {"q": jnp.mean(q)}

    def actor_loss(actor_params, critic_params, alpha, obs, expert_obs, expert_action, sac_weight, bc_weight):
        """sac_weight L_pi + bc_weight L_BC: L_pi = E_s sum_a pi(a|s) (alpha log pi(a|s) - min_i Q_i(s, a))
        on agent states, L_BC = -E log pi(a^e|s^e) on expert pairs (`expert_action` one-hot)."""
        logits = actor.apply(actor_params, obs)
        pi, logp = jax.nn.softmax(logits), jax.nn.log_softmax(logits)
        q = jax.lax.stop_gradient(jnp.min(critic.apply(critic_params, obs), axis=-2))
        l_sac = jnp.mean(jnp.sum(pi * (alpha * logp - q), axis=-1))
        entropy = jnp.mean(-jnp.sum(pi * logp, axis=-1))
        l_bc = -jnp.mean(jnp.sum(jax.nn.log_softmax(actor.apply(actor_params, expert_obs))
                                 * expert_action, axis=-1))
        loss = sac_weight * l_sac + bc_weight * l_bc
        return loss, {"entropy": entropy, "bc_ce": l_bc}

    def alpha_loss(log_alpha, entropy):
        """L_alpha = log alpha (H(pi(.|s)) - H_target), from the actor step's mean entropy."""
        return log_alpha * jax.lax.stop_gradient(entropy - target_entropy), {}

    return GridLosses(critic_loss=critic_loss, actor_loss=actor_loss, alpha_loss=alpha_loss)
