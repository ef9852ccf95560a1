"""Config validation: every check a run's settings must pass, each refusal naming the field
and the fix (`validate`, called by `Config.__post_init__`)."""

from __future__ import annotations

import dataclasses
import math

from tdil_jax.config import algorithms

VARIANTS = ("tdil+bc", "tdil+irl", "tdil")   # TDIL's variants (`Config.variant`)
REWARD_PATHS = ("faithful", "split", "split_bf16")   # how R_TDIL is computed (tdil_jax.agent.rewards, DESIGN.md §3)


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field and the fix."""


def validate(c) -> None:
    """Raises ConfigError, naming the field and the fix, unless `c` (a Config) is consistent."""
    def need(cond: bool, field: str, msg: str):
        if not cond:
            raise ConfigError(f"config field '{field}' = {getattr(c, field)!r}: {msg}")

    for name in ("total_env_steps", "num_envs", "chunk_env_steps", "eval_every", "eval_episodes",
                 "episode_length", "batch_size", "buffer_size", "checkpoint_every", "keep_checkpoints"):
        v = getattr(c, name)
        need(isinstance(v, int) and not isinstance(v, bool) and v > 0, name,
             "must be a positive integer")
    need(isinstance(c.preset, str) and c.preset != "", "preset", "must be a non-empty name")
    need(isinstance(c.warmup_steps, int) and c.warmup_steps >= 0, "warmup_steps", "must be >= 0")
    need(isinstance(c.eval_random_steps, int) and not isinstance(c.eval_random_steps, bool)
         and 0 <= c.eval_random_steps < c.episode_length, "eval_random_steps",
         f"must be an integer in [0, episode_length) = [0, {c.episode_length})")
    for f in dataclasses.fields(c):  # NaN / inf never make sense (and would crash the checks below)
        v = getattr(c, f.name)
        if isinstance(v, float) or f.type in (float, "float"):
            need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), f.name,
                 "must be a finite number")
    need(c.updates_per_env_step > 0, "updates_per_env_step", "must be > 0")
    g = c.updates_per_env_step * c.num_envs
    need(abs(g - round(g)) < 1e-9 and round(g) >= 1, "updates_per_env_step",
         f"updates_per_env_step x num_envs = {g:g} must be a whole number >= 1")
    need(c.chunk_env_steps % c.num_envs == 0, "chunk_env_steps",
         f"must be a multiple of num_envs ({c.num_envs})")
    need(c.eval_every % c.chunk_env_steps == 0, "eval_every",
         f"must be a multiple of chunk_env_steps ({c.chunk_env_steps})")
    need(c.batch_size <= c.buffer_size, "batch_size", "must not exceed buffer_size")
    need(c.warmup_steps >= c.batch_size, "warmup_steps",
         "must be at least batch_size so the first batch samples real data")
    need(0.0 <= c.gamma < 1.0, "gamma", "must lie in [0, 1)")
    for name in ("actor_lr", "critic_lr", "alpha_lr", "disc_lr", "gail_lr", "init_alpha"):
        need(getattr(c, name) > 0 and math.isfinite(getattr(c, name)), name, "must be a positive number")
    need(0.0 < c.tau <= 1.0, "tau", "must lie in (0, 1]")
    need(0.0 < c.disc_tau <= 1.0, "disc_tau", "must lie in (0, 1]")
    need(0.0 < c.alpha_pos < 1.0, "alpha_pos", "alpha must lie in (0, 1), e.g. 0.99")
    need(c.beta == -1.0 or 0.0 <= c.beta <= 1.0, "beta", "beta must lie in [0, 1] (or -1 for the variant default)")
    need(c.bc_weight == -1.0 or c.bc_weight >= 0.0, "bc_weight", "must be >= 0 (or -1 for the variant default)")
    need(c.algo in algorithms.names(), "algo", f"unknown algorithm; known: {', '.join(algorithms.names())}")
    need(c.variant in VARIANTS, "variant", f"unknown variant; known: {', '.join(VARIANTS)}")
    need(isinstance(c.relabel_every, int) and not isinstance(c.relabel_every, bool) and c.relabel_every >= 0,
         "relabel_every", "must be an integer >= 0 (0 = relabel every batch)")
    need(c.pwil_scale > 0, "pwil_scale", "must be > 0")
    need(c.pwil_sharpness > 0, "pwil_sharpness", "must be > 0")
    need(1 <= c.num_demos <= 3, "num_demos", "must be 1, 2 or 3")
    need(c.actor_filter > 0, "actor_filter", "must be > 0")
    need(c.q_norm >= 0, "q_norm", "must be >= 0 (0 = off; TD3+BC uses 2.5)")
    need(c.q_norm_scope in ("loss", "q"), "q_norm_scope", "known: loss (the whole actor loss), q (the Q term only)")
    need(c.q_norm_scope == "loss" or c.algo == "tdil", "q_norm_scope", "applies to TDIL's actor step (--algo tdil)")
    need(c.relative_reward >= 0, "relative_reward", "must be >= 0 (0: the raw sum; > 0: relative)")
    need(c.fixed_alpha == -1.0 or c.fixed_alpha > 0, "fixed_alpha", "must be > 0 (or -1: learned)")
    need(c.q_start >= 0, "q_start", "must be >= 0 gradient updates (0 = off)")
    need(c.q_start_entropy >= 0, "q_start_entropy", "must be >= 0 (0 = off)")
    need(c.q_start_entropy == 0 or c.q_start > 0, "q_start_entropy", "holds the entropy while q_start gates; set q_start > 0")
    need(c.warmup_actions in ("policy", "uniform"), "warmup_actions", "known: policy, uniform")
    need(c.actor_states in ("agent", "expert"), "actor_states", "known: agent (the paper), expert")
    need(c.actor_states == "agent" or c.algo == "tdil", "actor_states", "applies to TDIL's actor step (--algo tdil)")
    need(c.critic_entropy or c.algo == "tdil", "critic_entropy", "applies to TDIL's critic steps (--algo tdil)")
    need(c.actor_out_scale > 0, "actor_out_scale", "must be > 0 (1: Flax's default initialisation)")
    need(c.bc_lr > 0, "bc_lr", "must be > 0")
    need(not c.bc_own_optimizer or c.algo == "tdil", "bc_own_optimizer", "applies to TDIL's BC step (--algo tdil)")
    need(c.reward_path in REWARD_PATHS, "reward_path", "known: " + ", ".join(REWARD_PATHS))
    _validate_multistep(c, need)
    _validate_protocols(c, need)
    for name in ("hidden_sizes", "disc_hidden_sizes"):
        v = getattr(c, name)
        need(isinstance(v, tuple) and len(v) >= 1 and all(isinstance(h, int) and h > 0 for h in v),
             name, "must be a non-empty tuple of positive integers")
    from tdil_jax.envs import KNOWN_ENVS  # local import: envs imports nothing from here

    need(c.env in KNOWN_ENVS, "env", f"unknown environment; known: {', '.join(KNOWN_ENVS)}")
    from tdil_jax.envs import HEALTH_ENVS, TERMINATING_ENVS

    need(c.unhealthy_termination in ("task", "train", "train+eval"), "unhealthy_termination",
         "known: task, train, train+eval")
    need(c.unhealthy_termination == "task" or c.env in HEALTH_ENVS, "unhealthy_termination",
         f"{c.env} has no health condition; train / train+eval apply to {', '.join(HEALTH_ENVS)}")
    need(c.unhealthy_termination == "task" or c.train_terminate, "unhealthy_termination",
         "train / train+eval end training episodes when unhealthy, train_terminate=false runs them on: set one")

    need(c.train_terminate or c.env in TERMINATING_ENVS, "train_terminate",
         f"{c.env} has no unhealthy termination to switch off; false applies to {', '.join(TERMINATING_ENVS)}")


def _validate_protocols(c, need) -> None:
    from tdil_jax.envs import protocols
    from tdil_jax.envs import RESET_NOISE_ENVS

    ps = c.eval_protocols
    need(isinstance(ps, tuple) and all(isinstance(p, str) for p in ps), "eval_protocols",
         "must be a tuple of strings, e.g. random_start:20,reset_noise:0.05")
    try:
        parsed = protocols.parse_all(ps, c.episode_length)
    except protocols.ProtocolError as e:
        need(False, "eval_protocols", str(e))
    need(c.env in RESET_NOISE_ENVS or all(p.kind != "reset_noise" for p in parsed), "eval_protocols",
         f"{c.env} has no reset-noise scale: use random_start:K only (reset_noise runs on "
         f"{', '.join(RESET_NOISE_ENVS)})")


def default_multistep_weights(ks) -> tuple[float, ...]:
    """w_k = 1 / (k |K|): R^(k) on the expert path is about k (the next k expert states are
    reachable within k), so each weighted term is about 1/|K| there and R_tot keeps R_TDIL's
    scale; off the path the terms fall off with the steps to it (docs/MULTISTEP.md)."""
    return tuple(1.0 / (k * len(ks)) for k in ks)


def _validate_multistep(c, need) -> None:
    ks, ws = c.multistep_ks, c.multistep_weights
    need(isinstance(ks, tuple) and all(isinstance(k, int) and not isinstance(k, bool) for k in ks),
         "multistep_ks", "must be a tuple of integers, e.g. 1,2,4")
    need(isinstance(ws, tuple) and all(isinstance(w, (int, float)) and not isinstance(w, bool) for w in ws),
         "multistep_weights", "must be a tuple of numbers, e.g. 0.5,0.25,0.25")
    if not ks:
        need(not ws, "multistep_weights", "needs multistep_ks (set e.g. --set multistep_ks=1,2,4)")
        return
    need(ks[0] == 1, "multistep_ks", "must start with 1 (the one-step discriminator), e.g. 1,2,4")
    need(all(a < b for a, b in zip(ks, ks[1:])), "multistep_ks", "must be strictly increasing, e.g. 1,2,4")
    need(ks[-1] <= c.episode_length, "multistep_ks",
         f"k = {ks[-1]} exceeds episode_length ({c.episode_length}): no pair spans more than an episode")
    need(ks[-1] * c.num_envs <= c.buffer_size, "multistep_ks",
         f"a {ks[-1]}-step chain of {c.num_envs} envs needs {ks[-1] * c.num_envs} buffer slots; raise "
         f"buffer_size ({c.buffer_size}) or lower the largest k")
    need(c.algo == "tdil", "multistep_ks", f"multi-step proximity is part of TDIL: use --algo tdil (not {c.algo})")
    if ws:
        need(len(ws) == len(ks), "multistep_weights", f"needs one weight per k ({len(ks)} for {ks})")
        need(all(math.isfinite(w) for w in ws), "multistep_weights", "must be finite numbers")
        need(all(w >= 0 for w in ws), "multistep_weights", "each weight must be >= 0")
        need(any(w > 0 for w in ws), "multistep_weights", "at least one weight must be > 0")
