"""TDIL's levers beyond the paper (issues 28 and 44), composed around SAC's own steps so that
tdil_jax/agent/sac.py stays plain SAC. Each lever is in the program only when its config switch is on;
off, the step is the paper's bit for bit (tests/test_reference_streams.py).

  fixed_alpha      the authors' per-task temperature instead of the learned one
  q_norm = c       L_pi scaled by c / mean|Q| (detached; TD3+BC's lambda, Fujimoto & Gu 2021);
                   q_norm_scope = q scales the Q term only, alpha log pi - c Q / mean|Q|: with the
                   whole loss scaled, a Q that grows with alpha (the critic's -alpha log pi' term)
                   all but cancels alpha out of L_pi, so the temperature step barely moves the entropy
  bc_in_actor      the BC loss inside the actor step (TD3+BC's form) instead of a step of its own
  q_start = N      a BC warm start: for the first N updates the actor's SAC loss (alpha log pi - Q)
                   is gated off and the temperature is frozen at its value (neither the alpha step
                   nor the entropy term acts); then the paper's loss
  q_start_entropy = w  with q_start: while gated, the policy's entropy is held at SAC's target by
                   w (H - H_target)^2, H = -mean log pi, so the BC policy explores at SAC's scale
                   and the critic sees actions around it before its gradient steers the actor
  actor_states = expert   the actor's SAC loss on the demo batch's states instead of the replay
                   batch's (TD3+BC takes its Q term on the data's states): the critic is trained
                   on the demo's pairs and is about right there, far off on a fallen policy's states
                   (bench/q_vs_return.py); the selection of states is made in tdil.py's step 4
  critic_entropy = false   the critics' target without SAC's -alpha log pi' term (made in tdil.py's
                   steps 5-6): with actor_states=expert the policy is near-deterministic off the
                   demo, so that term is -100s per step on the buffer's states and, as alpha climbs,
                   outweighs R_TDIL in Q (bench/results/hopper_textbook_levers/q_vs_return/)
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from tdil_jax.agent.sac import SAC, SACState, actor_metrics, policy_aux, wmean


def temperature(sac_state: SACState, hp, fixed: bool):
    """The temperature SAC's steps use: None (SAC's own exp(log alpha)), or with the fixed-alpha
    lever switched on, `hp["fixed_alpha"]` where it is > 0."""
    if not fixed:
        return None
    return jnp.where(hp["fixed_alpha"] > 0, hp["fixed_alpha"], jnp.exp(sac_state.log_alpha))


def actor_loss(sac: SAC, actor_params, critic_params, alpha, obs, key, weights, q_norm=None, bc=None,
               gate=None, hold=None, q_only=False):
    """L_pi on `obs`, each state weighted by `weights` (the actor filter's mask); `q_norm`
    (> 0) rescales it by q_norm / mean|Q| (`q_only`: its Q term alone); `gate` (0 or 1) multiplies it (q_start), and while it
    is 0, `hold` = (target entropy, weight w) adds w (H - target)^2 (q_start_entropy); `bc` =
    (expert obs, expert actions, weight) adds weight x the BC loss."""
    logp, q, (mean, log_std) = sac.actor_terms(actor_params, critic_params, obs, key)
    if q_norm is None:
        loss = wmean(alpha * logp - q, weights)
    else:
        mean_abs_q = jax.lax.stop_gradient(wmean(jnp.abs(q), weights))
        scale = jnp.where(q_norm > 0, q_norm / jnp.maximum(mean_abs_q, 1e-6), 1.0)
        loss = (wmean(alpha * logp - scale * q, weights) if q_only
                else wmean(alpha * logp - q, weights) * scale)
    if gate is not None:
        loss = gate * loss
        if hold is not None:
            target, w = hold
            loss = loss + (1.0 - gate) * w * (-wmean(logp, weights) - target) ** 2
    aux = policy_aux(logp, mean, log_std, weights)
    if bc is not None:
        l_bc, m_bc = sac.bc_loss(actor_params, *bc)
        loss, aux = loss + l_bc, {**aux, **m_bc}
    return loss, aux


def _where_tree(on, new, old):
    return jax.tree_util.tree_map(lambda n, o: jnp.where(on, n, o), new, old)


def actor_alpha_step(sac: SAC, s: SACState, obs, key, weights, alpha: Optional[jax.Array] = None,
                     q_norm=None, bc=None, gate=None, hold=None, q_only=False):
    """SAC's actor step and temperature step with the levers: `alpha` (fixed) replaces exp(log
    alpha) in L_pi (log alpha is still stepped, unused); while `gate` is 0 the temperature and
    its optimiser keep their values, and so do the actor and its optimiser unless BC is inside
    the step or `hold`'s weight is > 0 (then the step is theirs alone)."""
    use_alpha = jnp.exp(s.log_alpha) if alpha is None else alpha
    new, loss, aux = sac.actor_step(s, lambda p, *a: actor_loss(sac, p, *a), s.critic_params, use_alpha, obs,
                                    key, weights, q_norm, bc, gate, hold, q_only)
    new = sac.alpha_step(new, aux["logp"])
    if gate is not None:
        on = gate > 0
        new = new.replace(**{f: _where_tree(on, getattr(new, f), getattr(s, f)) for f in ("log_alpha", "alpha_opt_state")})
        if bc is None:
            moves = on if hold is None else on | (hold[1] > 0)
            new = new.replace(**{f: _where_tree(moves, getattr(new, f), getattr(s, f))
                                 for f in ("actor_params", "actor_opt_state")})
    return new, actor_metrics(loss, jnp.exp(new.log_alpha) if alpha is None else alpha, aux)
