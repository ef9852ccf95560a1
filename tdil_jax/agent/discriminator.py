"""How the transition discriminator is trained (paper Eq. 8-10, docs/DESIGN.md §1-2) and the GAIL
discriminator (docs/DESIGN.md §4). How a discriminator becomes reward is in `rewards.py`.

Samples for the transition discriminator D(s_i, s_j) from an agent batch of B transitions:
  positives      (s, s')              weight alpha          (Eq. 9)
  easy negatives (s, roll(s', 1))     weight 1 - alpha      (Eq. 10, another transition's s')
  hard negatives (s', s)              weight 1              (Eq. 10, reversed pairs)
Loss: mean over the 3B (2B without hard negatives) samples of weight x BCE. The accuracy on
all three sets is always reported: without hard negatives the reversed pairs are evaluated
(no gradient) but not trained on.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def td_pairs(obs, next_obs, hard_negatives: bool = True):
    """The (x, y, label, kind) sample sets of one batch; kind 0 = pos, 1 = easy, 2 = hard."""
    easy_y = jnp.roll(next_obs, 1, axis=0)  # next state of the neighbouring transition
    xs, ys = [obs, obs], [next_obs, easy_y]
    kinds = [0, 1]
    if hard_negatives:
        xs.append(next_obs)
        ys.append(obs)
        kinds.append(2)
    return xs, ys, kinds


def td_loss(logit_fn, params, obs, next_obs, alpha, hard_negatives: bool = True):
    """Weighted BCE of the transition discriminator. `logit_fn(params, x, y) -> [B]` logits.

    Returns (loss, metrics) with the accuracy (threshold 0.5) on each of the three sample
    sets; with `hard_negatives` off the hard set is scored but not in the loss."""
    xs, ys, kinds = td_pairs(obs, next_obs, hard_negatives=True)
    losses, metrics = [], {}
    names = {0: "pos", 1: "easy", 2: "hard"}
    for x, y, kind in zip(xs, ys, kinds):
        logit = logit_fn(params, x, y)
        if kind == 2 and not hard_negatives:  # evaluated only
            logit = jax.lax.stop_gradient(logit)
            metrics["td/acc_hard"] = jnp.mean((logit < 0).astype(jnp.float32))
            continue
        if kind == 0:
            bce, weight, correct = jax.nn.softplus(-logit), alpha, logit > 0
        else:
            bce, weight = jax.nn.softplus(logit), (1.0 - alpha) if kind == 1 else 1.0
            correct = logit < 0
        losses.append(weight * bce)
        metrics[f"td/acc_{names[kind]}"] = jnp.mean(correct.astype(jnp.float32))
    loss = jnp.mean(jnp.concatenate(losses))
    metrics["td/loss"] = loss
    return loss, metrics


def multistep_td_loss(logit_fn, params, pairs, ks, alpha, hard_negatives: bool = True):
    """Sum over heads of `td_loss`: head h of `logit_fn(params, x, y) -> [B, K]` is D^(k)
    for k = ks[h], trained on its own positives pairs[h] = (s_t, s_{t+i}), i <= k, with
    the same easy (rolled) and hard (reversed) negatives (docs/MULTISTEP.md).

    Metrics keep td_loss's names for k = 1 and get a `td/k{k}/` prefix for k > 1."""
    total, metrics = None, {}
    for h, (k, (x, y)) in enumerate(zip(ks, pairs)):
        loss, m = td_loss(lambda p, a, b, h=h: logit_fn(p, a, b)[..., h], params, x, y, alpha,
                          hard_negatives)
        metrics.update(m if k == 1 else {f"td/k{k}/" + n[len("td/"):]: v for n, v in m.items()})
        total = loss if total is None else total + loss
    if len(ks) > 1:
        metrics["td/loss_all_k"] = total
    return total, metrics


def gail_loss(logit_fn, params, expert_obs, expert_action, agent_obs, agent_action):
    """BCE of D_gail(s, a): expert pairs labelled 1, agent pairs 0 (no gradient penalty)."""
    le = logit_fn(params, expert_obs, expert_action)
    la = logit_fn(params, agent_obs, agent_action)
    loss = 0.5 * (jnp.mean(jax.nn.softplus(-le)) + jnp.mean(jax.nn.softplus(la)))
    acc = 0.5 * (jnp.mean((le > 0).astype(jnp.float32)) + jnp.mean((la < 0).astype(jnp.float32)))
    return loss, {"gail/loss": loss, "gail/acc": acc}


def target_update(params, target_params, rate):
    """D_hat <- rate * D + (1 - rate) * D_hat (docs/DESIGN.md §2, rate 1e-4)."""
    return optax.incremental_update(params, target_params, rate)
