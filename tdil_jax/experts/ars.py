"""Augmented Random Search (Mania, Guy & Recht 2018, "ARS V2-t"): a linear expert for the tasks
where SAC on two CPU cores stalls (ant stands still at ~900; bench/results/cpu_ant_expert/).

A policy is `a = clip(M x, -1, 1)` with `x = (s - mu) / sigma`, `mu, sigma` the running statistics
of the states visited; with `phase_harmonics` K > 0, x also holds sin and cos of 2 pi k t / P
(k = 1..K, t the step of the episode), a clock for gaits that small feedback gains cannot make. One iteration (`ARS.step`, one XLA program): draw N directions `delta_k`, roll out
`M ± nu delta_k` (antithetic pairs share a reset key) for one episode each, keep the b directions
with the largest `max(r+, r-)`, and step `M += alpha / (b sigma_R) sum_k (r+_k - r-_k) delta_k`
with `sigma_R` the std of those 2b returns. Training returns may subtract a per-step shift (the
paper removes the survival bonus of ant / hopper / walker / humanoid so that standing still does
not pay); evaluation always scores the env's own reward.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.config.validation import ConfigError


@dataclasses.dataclass(frozen=True)
class ARSConfig:
    """ARS settings; `ARS_PRESETS` holds each env's."""

    env: str = "ant"
    seed: int = 0
    iterations: int = 1000           # upper bound; --time-limit usually ends a session first
    num_directions: int = 60         # N
    top_directions: int = 20         # b <= N
    step_size: float = 0.015         # alpha
    noise: float = 0.025             # nu
    reward_shift: float = 1.0        # subtracted from each training step's reward (survival bonus)
    train_terminate: bool = True     # false: training episodes of ant / humanoid run on when unhealthy
    train_ctrl_cost: float = -1.0    # >= 0: the training env's action-cost weight; < 0: the env's own
    phase_harmonics: int = 0         # K > 0: the policy also sees sin / cos(2 pi k t / P), k = 1..K
    phase_period: int = 20           # P, in env steps
    episode_length: int = 1000       # H
    eval_every: int = 10             # iterations between evaluations (and checkpoints)
    eval_episodes: int = 5

    def __post_init__(self):
        def need(ok, field, why):
            if not ok:
                raise ConfigError(f"ARS {field}={getattr(self, field)!r}: {why}")
        for f in ("iterations", "num_directions", "top_directions", "episode_length", "eval_every",
                  "eval_episodes"):
            need(isinstance(getattr(self, f), int) and getattr(self, f) >= 1, f, "must be a positive integer")
        need(self.top_directions <= self.num_directions, "top_directions", "must be <= num_directions")
        for f in ("step_size", "noise"):
            need(getattr(self, f) > 0 and math.isfinite(getattr(self, f)), f, "must be a positive number")
        need(math.isfinite(self.reward_shift), "reward_shift", "must be a finite number")
        need(isinstance(self.train_terminate, bool), "train_terminate", "must be true or false")
        need(math.isfinite(self.train_ctrl_cost), "train_ctrl_cost", "must be a finite number")
        need(isinstance(self.phase_harmonics, int) and self.phase_harmonics >= 0, "phase_harmonics",
             "must be an integer >= 0")
        need(isinstance(self.phase_period, int) and self.phase_period >= 2, "phase_period",
             "must be an integer >= 2 (env steps per cycle)")

    @property
    def shapes_training(self) -> bool:
        """Whether training episodes run in an env other than the task's own."""
        return not self.train_terminate or self.train_ctrl_cost >= 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


ARS_PRESETS: dict[str, dict[str, Any]] = {
    # N, b, alpha, nu: the paper's; the survival bonus kept (with it removed the ant learns to
    # fall at once) and the action cost cut to 0.05 in training (at 0.5 ARS stands still):
    # bench/results/cpu_ant_ars/
    "ant": dict(num_directions=60, top_directions=20, step_size=0.015, noise=0.025, reward_shift=0.0,
                train_ctrl_cost=0.05),
    "point": dict(num_directions=8, top_directions=4, step_size=0.05, noise=0.05, reward_shift=0.0,
                  episode_length=50, eval_episodes=4),
}


@struct.dataclass
class ObsStats:
    """Running count, mean and sum of squared deviations of the states visited (Chan et al.'s merge)."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @classmethod
    def zeros(cls, obs_size: int) -> "ObsStats":
        return cls(count=jnp.zeros(()), mean=jnp.zeros(obs_size), m2=jnp.zeros(obs_size))

    def merge(self, count, total, total_sq) -> "ObsStats":
        """Adds a batch given by its count, sum and sum of squares."""
        n = self.count + count
        b_mean = total / jnp.maximum(count, 1.0)
        b_m2 = total_sq - count * b_mean ** 2
        d = b_mean - self.mean
        mean = self.mean + d * count / jnp.maximum(n, 1.0)
        m2 = self.m2 + jnp.maximum(b_m2, 0.0) + d ** 2 * self.count * count / jnp.maximum(n, 1.0)
        return ObsStats(count=n, mean=mean, m2=m2)

    def std(self) -> jax.Array:
        """Standard deviation; 1 before two states were seen, and never below 1e-2."""
        var = self.m2 / jnp.maximum(self.count, 1.0)
        return jnp.where(self.count > 1, jnp.sqrt(jnp.maximum(var, 1e-4)), 1.0)


@struct.dataclass
class ARSState:
    weights: jax.Array        # M, [action_size, obs_size]
    stats: ObsStats
    key: jax.Array
    iteration: jax.Array      # int32
    env_steps: jax.Array      # float32: environment steps of training episodes (until each ends)
    best_weights: jax.Array   # the best-evaluated policy so far (oracle selection, as the SAC expert)
    best_stats: ObsStats
    best_return: jax.Array


def policy_params(weights, stats: ObsStats, period: int = 1) -> dict[str, jax.Array]:
    return {"weights": weights, "mean": stats.mean, "std": stats.std(), "period": jnp.asarray(float(period))}


def act(params, obs, t=0):
    """The deterministic linear policy at step `t` of the episode (`collect_episodes(timed=True)`'s
    policy_fn); the clock's harmonics are the weight columns beyond the observation's."""
    x = (obs - params["mean"]) / params["std"]
    k = (params["weights"].shape[-1] - x.shape[-1]) // 2
    if k:
        angle = 2 * jnp.pi * t / params["period"] * jnp.arange(1, k + 1)
        x = jnp.concatenate([x, jnp.sin(angle), jnp.cos(angle)])
    return jnp.clip(params["weights"] @ x, -1.0, 1.0)


class ARS:
    """Closes over the (unbatched brax) env and the config; `init`, `step`, `evaluate` are pure.
    `train_env` (default `env`) runs the training episodes, `env` the evaluations."""

    def __init__(self, env, cfg: ARSConfig, obs_size: int, action_size: int, train_env=None):
        self.env, self.cfg = env, cfg
        self.train_env = env if train_env is None else train_env
        self.obs_size, self.action_size = int(obs_size), int(action_size)
        self.step = jax.jit(self._step)
        self.evaluate = jax.jit(self._evaluate)

    def init(self, key) -> ARSState:
        w = jnp.zeros((self.action_size, self.obs_size + 2 * self.cfg.phase_harmonics))
        stats = ObsStats.zeros(self.obs_size)
        return ARSState(weights=w, stats=stats, key=key, iteration=jnp.zeros((), jnp.int32),
                        env_steps=jnp.zeros(()), best_weights=w, best_stats=stats,
                        best_return=jnp.full((), -jnp.inf))

    def params(self, weights, stats: ObsStats) -> dict[str, jax.Array]:
        """The policy's parameters (`act`) for weights and statistics."""
        return policy_params(weights, stats, self.cfg.phase_period)

    def _rollout(self, weights, params, keys, env=None, shift=0.0):
        """One episode of `env` (default: the evaluation env) per row of `weights` [n, A, O] with
        reset keys [n]: (return less `shift` per step, return, length, obs count / sum / sum of
        squares over the steps taken)."""
        env = self.env if env is None else env
        state = jax.vmap(env.reset)(keys)
        n = weights.shape[0]

        def body(carry, t):
            state, alive, shifted, ret, length, cnt, tot, sq = carry
            action = jax.vmap(lambda w, o: act({**params, "weights": w}, o, t))(weights, state.obs)
            nxt = jax.vmap(env.step)(state, action)
            obs = jnp.where(alive[:, None], state.obs, 0.0)
            shifted = shifted + jnp.where(alive, nxt.reward - shift, 0.0)
            ret = ret + jnp.where(alive, nxt.reward, 0.0)
            length = length + alive
            carry = (nxt, alive & (nxt.done < 0.5), shifted, ret, length,
                     cnt + alive.sum(), tot + obs.sum(0), sq + (obs ** 2).sum(0))
            return carry, None

        z = jnp.zeros(n)
        zo = jnp.zeros(self.obs_size)
        carry0 = (state, jnp.ones(n, bool), z, z, z, jnp.zeros(()), zo, zo)
        (_, _, shifted, ret, length, cnt, tot, sq), _ = jax.lax.scan(
            body, carry0, jnp.arange(self.cfg.episode_length))
        return shifted, ret, length, (cnt, tot, sq)

    def _step(self, state: ARSState):
        cfg = self.cfg
        key, k_dirs, k_reset = jax.random.split(state.key, 3)
        n, b = cfg.num_directions, cfg.top_directions
        deltas = jax.random.normal(k_dirs, (n, *state.weights.shape))
        params = self.params(state.weights, state.stats)
        weights = jnp.concatenate([state.weights + cfg.noise * deltas, state.weights - cfg.noise * deltas])
        reset = jax.random.split(k_reset, n)
        shifted, ret, length, obs_batch = self._rollout(weights, params, jnp.concatenate([reset, reset]),
                                                        self.train_env, cfg.reward_shift)
        r_plus, r_minus = shifted[:n], shifted[n:]
        top = jnp.argsort(-jnp.maximum(r_plus, r_minus))[:b]
        sigma = jnp.std(jnp.concatenate([r_plus[top], r_minus[top]]))
        grad = jnp.einsum("k,kao->ao", r_plus[top] - r_minus[top], deltas[top])
        new_w = state.weights + cfg.step_size / (b * jnp.maximum(sigma, 1e-6)) * grad
        new = state.replace(weights=new_w, stats=state.stats.merge(*obs_batch), key=key,
                            iteration=state.iteration + 1, env_steps=state.env_steps + length.sum())
        metrics = {"train/return": ret.mean(), "train/return_max": ret.max(),
                   "train/shifted_return": shifted.mean(), "train/length": length.mean(),
                   "reward_std": sigma, "weight_norm": jnp.linalg.norm(new_w)}
        return new, metrics

    def _evaluate(self, state: ARSState, key):
        """The current policy on `eval_episodes` fresh resets (the env's own reward); keeps the
        best-evaluated policy in the state."""
        cfg = self.cfg
        params = self.params(state.weights, state.stats)
        weights = jnp.broadcast_to(state.weights, (cfg.eval_episodes, *state.weights.shape))
        _, ret, length, _ = self._rollout(weights, params, jax.random.split(key, cfg.eval_episodes))
        mean = ret.mean()
        better = mean > state.best_return
        pick = lambda new, old: jax.tree_util.tree_map(lambda a, c: jnp.where(better, a, c), new, old)
        state = state.replace(best_weights=pick(state.weights, state.best_weights),
                              best_stats=pick(state.stats, state.best_stats),
                              best_return=jnp.where(better, mean, state.best_return))
        return state, {"eval/return": mean, "eval/return_std": ret.std(), "eval/length": length.mean(),
                       "eval/return_min": ret.min()}
