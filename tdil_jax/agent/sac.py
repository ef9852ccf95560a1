"""Soft actor-critic (docs/DESIGN.md §6): losses as pure functions of the parameters each one reads
(as Brax's `make_losses`), update steps that read and write one `SACState` pytree.

Losses (Haarnoja et al., 2018):
  critic  L_Q  = 1/2 sum_i E[(Q_i(s,a) - y)^2],  y = r + gamma (1 - d) (min_i Qbar_i(s',a') - alpha log pi(a'|s'))
  actor   L_pi = E[alpha log pi(a|s) - min_i Q_i(s,a)],  a ~ pi(.|s)
  alpha   L_a  = E[-log alpha (log pi(a|s) + H_target)],  H_target = -|A|
A learner that changes L_pi (TDIL's levers, tdil_jax/agent/levers.py) composes it from
`actor_terms` and steps it with `actor_step` / `alpha_step`; `critic_step` takes the
learner's reward and, optionally, a temperature other than exp(log alpha).
Learning rates sit in the optimiser states (`optax.inject_hyperparams`; each state field is
declared with the Config field it holds, `hparams.opt_state_of`) and gamma, tau in `hp`, the
run's `Hparams`, so a sweep may vmap over them without recompiling.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from tdil_jax.config.hparams import Hparams, opt_state_of
from tdil_jax.agent.networks import MLP, Actor, TwinCritic, deterministic_action, sample_action
from tdil_jax.envs.types import Transition


@struct.dataclass
class SACState:
    actor_params: Any
    critic_params: Any
    target_critic_params: Any
    log_alpha: jax.Array
    actor_opt_state: Any = opt_state_of("actor_lr")
    critic_opt_state: Any = opt_state_of("critic_lr")
    alpha_opt_state: Any = opt_state_of("alpha_lr")


def adam(lr: float) -> optax.GradientTransformation:
    """Adam whose learning rate lives in its state (vmappable across a sweep)."""
    return optax.inject_hyperparams(optax.adam)(learning_rate=lr)


def grad_step(loss_fn, params, opt_state, optimizer, *args):
    """One optimiser step on `loss_fn(params, *args) -> (loss, aux)`."""
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss, aux


def wmean(x, w):
    """The mean of `x`, weighted by `w` (None: equally)."""
    if w is None:
        return jnp.mean(x)
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def policy_aux(logp, mean, log_std, weights=None) -> dict:
    """What the policy's entropy is made of: mean log pi, its Gaussian's width, and the share of
    mean actions pinned at the tanh's ends (where a BC gradient through tanh vanishes)."""
    return {"logp": wmean(logp, weights), "log_std": wmean(jnp.mean(log_std, -1), weights),
            "saturation": wmean(jnp.mean(jnp.abs(deterministic_action(mean)) > 0.99, -1), weights)}


def scale_output_kernel(actor_params, scale: float):
    """The actor's params with its output layer's kernel times `scale` (`Config.actor_out_scale`)."""
    mlp = actor_params["params"]["MLP_0"]
    last = MLP.layer_name(len(mlp) - 1)
    out = {**mlp, last: {**mlp[last], "kernel": mlp[last]["kernel"] * scale}}
    return {**actor_params, "params": {**actor_params["params"], "MLP_0": out}}


def actor_metrics(loss, alpha, aux) -> dict:
    """The logged metrics of an actor + temperature step."""
    return {"actor_loss": loss, "alpha": alpha, "entropy": -aux["logp"], "policy_log_std": aux["log_std"],
            "action_saturation": aux["saturation"], **({"bc_mse": aux["bc_mse"]} if "bc_mse" in aux else {})}


class SAC:
    """Networks, optimisers and update functions of SAC for one observation/action size.

    Holds only static things; every method is a pure function of explicit arguments.
    """

    def __init__(self, cfg, obs_size: int, action_size: int):
        self.obs_size, self.action_size = obs_size, action_size
        self.actor = Actor(tuple(cfg.hidden_sizes), action_size)
        self.critic = TwinCritic(tuple(cfg.hidden_sizes), layer_norm=cfg.critic_layer_norm)
        self.actor_opt = adam(cfg.actor_lr)
        self.critic_opt = adam(cfg.critic_lr)
        self.alpha_opt = adam(cfg.alpha_lr)
        self.target_entropy = -cfg.target_entropy_scale * action_size
        self.bootstrap_terminal = cfg.bootstrap_terminal
        self.init_alpha = cfg.init_alpha
        self.actor_out_scale = cfg.actor_out_scale

    def init(self, key: jax.Array) -> SACState:
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros((1, self.obs_size))
        act = jnp.zeros((1, self.action_size))
        actor_params = self.actor.init(k_actor, obs)
        if self.actor_out_scale != 1.0:
            actor_params = scale_output_kernel(actor_params, self.actor_out_scale)
        critic_params = self.critic.init(k_critic, obs, act)
        log_alpha = jnp.log(jnp.float32(self.init_alpha))
        return SACState(actor_params=actor_params, critic_params=critic_params,
                        target_critic_params=critic_params, log_alpha=log_alpha,
                        actor_opt_state=self.actor_opt.init(actor_params),
                        critic_opt_state=self.critic_opt.init(critic_params),
                        alpha_opt_state=self.alpha_opt.init(log_alpha))

    # Acting ---------------------------------------------------------------------------
    def act(self, actor_params, obs, key):
        """Stochastic action in [-1, 1]."""
        mean, log_std = self.actor.apply(actor_params, obs)
        return sample_action(mean, log_std, key)[0]

    def act_deterministic(self, actor_params, obs):
        mean, _ = self.actor.apply(actor_params, obs)
        return deterministic_action(mean)

    # Losses: each takes the parameters it reads, the differentiated ones first ----------
    def critic_loss(self, critic_params, target_critic_params, actor_params, alpha, batch: Transition,
                    reward, key, gamma):
        """L_Q against the target y from the target critics and a fresh next action."""
        mean, log_std = self.actor.apply(actor_params, batch.next_obs)
        next_a, next_logp = sample_action(mean, log_std, key)
        next_q = jnp.min(self.critic.apply(target_critic_params, batch.next_obs, next_a), -1)
        cont = 1.0 if self.bootstrap_terminal else 1.0 - batch.terminated.astype(jnp.float32)
        y = jax.lax.stop_gradient(reward + gamma * cont * (next_q - alpha * next_logp))
        q = self.critic.apply(critic_params, batch.obs, batch.action)
        loss = 0.5 * jnp.sum(jnp.mean((q - y[:, None]) ** 2, axis=0))
        return loss, {"q": jnp.mean(q), "target_q": jnp.mean(y)}

    def actor_terms(self, actor_params, critic_params, obs, key):
        """The per-state parts of L_pi for a ~ pi(.|s): (log pi(a|s) [B], min_i Q_i(s, a) [B],
        (mean, log_std)), so a learner can weight, gate or rescale them (tdil_jax/agent/levers.py)."""
        mean, log_std = self.actor.apply(actor_params, obs)
        a, logp = sample_action(mean, log_std, key)
        q = jnp.min(self.critic.apply(critic_params, obs, a), -1)
        return logp, q, (mean, log_std)

    def actor_loss(self, actor_params, critic_params, alpha, obs, key):
        """L_pi on `obs`, and what the policy's entropy is made of (`policy_aux`)."""
        logp, q, (mean, log_std) = self.actor_terms(actor_params, critic_params, obs, key)
        return jnp.mean(alpha * logp - q), policy_aux(logp, mean, log_std)

    def alpha_loss(self, log_alpha, logp):
        """L_a from the actor step's mean log-probability."""
        return -log_alpha * jax.lax.stop_gradient(logp + self.target_entropy), {}

    # Update steps ---------------------------------------------------------------------
    def critic_step(self, sac: SACState, batch: Transition, key, hp, reward=None, alpha=None):
        """`alpha`: the temperature to use (default exp(log alpha); a learner's fixed-alpha lever)."""
        reward = batch.reward if reward is None else reward
        alpha = jnp.exp(sac.log_alpha) if alpha is None else alpha
        params, opt, loss, aux = grad_step(self.critic_loss, sac.critic_params, sac.critic_opt_state,
                                           self.critic_opt, sac.target_critic_params, sac.actor_params,
                                           alpha, batch, reward, key, hp["gamma"])
        return sac.replace(critic_params=params, critic_opt_state=opt), {"critic_loss": loss, **aux}

    def actor_step(self, sac: SACState, loss_fn, *args):
        """One actor step on `loss_fn(actor_params, *args) -> (loss, aux)` (`actor_loss`, or a
        learner's composition of `actor_terms`): (state, loss, aux)."""
        params, opt, loss, aux = grad_step(loss_fn, sac.actor_params, sac.actor_opt_state, self.actor_opt, *args)
        return sac.replace(actor_params=params, actor_opt_state=opt), loss, aux

    def alpha_step(self, sac: SACState, logp) -> SACState:
        """The temperature step on an actor step's mean log-probability."""
        log_alpha, a_opt, _, _ = grad_step(self.alpha_loss, sac.log_alpha, sac.alpha_opt_state, self.alpha_opt, logp)
        return sac.replace(log_alpha=log_alpha, alpha_opt_state=a_opt)

    def actor_alpha_step(self, sac: SACState, obs, key):
        """Actor step, then the temperature step on the same states' log-probabilities."""
        sac, loss, aux = self.actor_step(sac, self.actor_loss, sac.critic_params, jnp.exp(sac.log_alpha), obs, key)
        sac = self.alpha_step(sac, aux["logp"])
        return sac, actor_metrics(loss, jnp.exp(sac.log_alpha), aux)

    def bc_loss(self, actor_params, obs, action, weight):
        mean, _ = self.actor.apply(actor_params, obs)
        mse = jnp.mean((deterministic_action(mean) - action) ** 2)
        return weight * mse, {"bc_mse": mse}

    def bc_step(self, sac: SACState, obs, action, weight):
        """BC on expert (s, a) with the actor's optimiser: MSE(tanh(mean(s)), a) x weight."""
        params, opt, _, aux = grad_step(self.bc_loss, sac.actor_params, sac.actor_opt_state,
                                        self.actor_opt, obs, action, weight)
        return sac.replace(actor_params=params, actor_opt_state=opt), aux

    def target_update(self, sac: SACState, hp) -> SACState:
        return sac.replace(target_critic_params=optax.incremental_update(
            sac.critic_params, sac.target_critic_params, hp["tau"]))

    def update(self, sac: SACState, batch: Transition, key, hp: Hparams):
        """Plain SAC on ground-truth reward: critic, actor + alpha, critic target."""
        k_critic, k_actor = jax.random.split(key)
        sac, m1 = self.critic_step(sac, batch, k_critic, hp)
        sac, m2 = self.actor_alpha_step(sac, batch.obs, k_actor)
        return self.target_update(sac, hp), {**m1, **m2}
