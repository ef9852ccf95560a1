"""How discriminators become reward (paper Eq. 7 and 11, docs/DESIGN.md §3-5, "Cost model"; docs/DESIGN.md).

R_TDIL(s') = sum_j D_hat(s', s^e_j) over the expert next states s^e_1..s^e_T: a raw sum of
probabilities, no mean, log or clipping. R_IRL(s, a) = D_gail(s, a). The aggregate is
R_agg = beta R_IRL + (1 - beta) R_TDIL.

Reward paths for R_TDIL (the config field `reward_path`):
  faithful    every (s', s^e_j) pair through the whole MLP, as the reference does.
  split       the first layer is linear in concat(s', s^e): W [s'; s^e] = W_a s' + W_b s^e,
              so each side is projected once ([B,H] and [N,H]) and broadcast-added; the
              same function up to fp32 rounding.
  split_bf16  split, with the hidden layers' matmuls in bf16 (fp32 accumulation and
              sigmoid); close to the faithful path within bf16 rounding.

Multi-step proximity (paper appendix A5, docs/MULTISTEP.md): with a K-head D̂ (one logit
per k) R^(k)(s') = sum_j D_hat^(k)(s', s^e_j) and R_tot = sum_k w_k R^(k). Every path
computes the K heads from one pass of the shared hidden layers, so R_tot costs one R_TDIL
plus a K-wide output layer.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tdil_jax.config import REWARD_PATHS
from tdil_jax.agent.networks import PairDiscriminator


def pair_probs_faithful(logit_fn, params, x, ys):
    """P[b, j] = sigmoid(logit(x_b, y_j)) for every pair, the full MLP on each."""
    def row(xb):
        return jax.nn.sigmoid(logit_fn(params, jnp.broadcast_to(xb, ys.shape), ys))
    return jax.vmap(row)(x)


def _split_hidden(params, x, ys, compute_dtype):
    """The last hidden activations [B, N, H] of every (x_b, y_j) pair via the first-layer
    split (`PairDiscriminator.layers`), and the output layer."""
    layers = PairDiscriminator.layers(params, x.shape[-1])
    hx = x @ layers.w_x + layers.b      # [B, H]
    hy = ys @ layers.w_y                # [N, H]
    h = jax.nn.relu(hx[:, None, :] + hy[None, :, :]).astype(compute_dtype)   # [B, N, H]
    for layer in layers.hidden:
        h = jnp.dot(h, layer["kernel"].astype(compute_dtype), preferred_element_type=jnp.float32)
        h = jax.nn.relu(h + layer["bias"]).astype(compute_dtype)
    return h, layers.out


def pair_probs_split(params, x, ys, compute_dtype=jnp.float32):
    """Same as `pair_probs_faithful` via the first-layer split; hidden layers in compute_dtype."""
    h, last = _split_hidden(params, x, ys, compute_dtype)
    logit = jnp.dot(h, last["kernel"].astype(compute_dtype), preferred_element_type=jnp.float32)
    return jax.nn.sigmoid(logit[..., 0] + last["bias"][0])


def tdil_reward(logit_fn, params, next_obs, expert_next_obs, path: str = "faithful", weights=None):
    """R_TDIL for a batch of next states [B, d] against expert next states [N, d] -> [B].

    With `weights` [K] (a K-head D, docs/MULTISTEP.md) the multi-step
    R_tot(s') = sum_j sum_k w_k D_hat^(k)(s', s^e_j) instead: the weights are applied to the
    pair probabilities before the one sum over j, so a one-head D with w = (1,) runs the
    ops of R_TDIL and gives its bits (tested; weighting the per-k sums after the reduction
    changes how the compiler fuses it, and so the rounding)."""
    if weights is not None:
        probs = head_probs(logit_fn, params, next_obs, expert_next_obs, path)
        total = probs[0] * weights[0]
        for k in range(1, len(probs)):
            total = total + probs[k] * weights[k]
        return jnp.sum(total, axis=-1)
    if path == "faithful":
        probs = pair_probs_faithful(logit_fn, params, next_obs, expert_next_obs)
    elif path == "split":
        probs = pair_probs_split(params, next_obs, expert_next_obs)
    elif path == "split_bf16":
        probs = pair_probs_split(params, next_obs, expert_next_obs, jnp.bfloat16)
    else:
        raise ValueError(f"unknown reward path {path!r}; known: {', '.join(REWARD_PATHS)}")
    return jnp.sum(probs, axis=-1)


def head_probs(logit_fn, params, x, ys, path: str = "faithful") -> list:
    """[D^(k)(x_b, y_j)] for every head of a multi-head D: K arrays [B, N]. The hidden layers
    run once for all heads (on `path`); each head's output takes the one-head ops."""
    if path == "faithful":
        logits = jax.vmap(lambda xb: logit_fn(params, jnp.broadcast_to(xb, ys.shape), ys))(x)  # [B, N, K]
        return [jax.nn.sigmoid(logits[..., k]) for k in range(logits.shape[-1])]
    if path not in ("split", "split_bf16"):
        raise ValueError(f"unknown reward path {path!r}; known: {', '.join(REWARD_PATHS)}")
    h, last = _split_hidden(params, x, ys, jnp.bfloat16 if path == "split_bf16" else jnp.float32)
    logits = jnp.dot(h, last["kernel"].astype(h.dtype), preferred_element_type=jnp.float32)  # [B, N, K]
    return [jax.nn.sigmoid(logits[..., k] + last["bias"][k]) for k in range(logits.shape[-1])]


def head_rewards(logit_fn, params, next_obs, expert_next_obs, path: str = "faithful"):
    """R^(k)(s') = sum_j D_hat^(k)(s', s^e_j) for every head: [B, K] (maps and logs)."""
    probs = head_probs(logit_fn, params, next_obs, expert_next_obs, path)
    return jnp.stack([jnp.sum(p, axis=-1) for p in probs], axis=-1)


def gail_reward(logit_fn, params, obs, action):
    """R_IRL(s, a) = D_gail(s, a), the probability itself."""
    return jax.nn.sigmoid(logit_fn(params, obs, action))


def actor_filter_mask(r_agent, r_expert, factor):
    """1.0 for agent samples whose reward < factor x mean expert reward (docs/DESIGN.md §7), else 0.0."""
    return (r_agent < factor * jnp.mean(r_expert)).astype(jnp.float32)


def aggregate(r_irl, r_tdil, beta):
    """R_agg = beta R_IRL + (1 - beta) R_TDIL (paper Eq. 11)."""
    return beta * r_irl + (1.0 - beta) * r_tdil


def relative(r_agent, r_expert, on):
    """The relative-reward lever (config `relative_reward`): both batches' R_TDIL divided by the
    expert batch's mean R_TDIL (detached) where `on` > 0, else unchanged; on the demo the
    reward is then about 1 per step, so Q is about 1 / (1 - gamma) (the paper's relative
    reward, §4.6)."""
    scale = jax.lax.stop_gradient(jnp.where(on > 0, 1.0 / jnp.maximum(jnp.mean(r_expert), 1e-6), 1.0))
    return r_agent * scale, r_expert * scale
