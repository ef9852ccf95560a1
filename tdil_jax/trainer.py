"""The train-state pytree, the `Trainer` bundle of jitted functions, and plain SAC on the
environment's own reward (the expert trainer's learner).

Shape of a run: `init(key)` -> `prefill(state)` (a scan of warm-up env steps) -> repeated
`train_chunk(state)` = `lax.scan` of `train_step` over K iterations, jitted once with the
state donated. One iteration = one step of `num_envs` environments + insert, then
G = updates_per_env_step x num_envs gradient updates (an inner scan).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax import buffer as buffer_lib
from tdil_jax.envs import BatchedEnv, EnvState, make_env
from tdil_jax.rollout import env_step_insert, make_evaluator, make_prefill
from tdil_jax.sac import SAC, SACState


@struct.dataclass
class TrainState:
    sac: SACState
    buffer: buffer_lib.BufferState
    env_state: EnvState
    key: jax.Array           # raw uint32 PRNG key: the training stream
    env_steps: jax.Array     # int32, environment steps taken (all envs)
    grad_steps: jax.Array    # int32, gradient updates done
    hparams: dict            # dynamic coefficients (sweepable), float32 scalars
    extra: Any = None        # algorithm-specific state (TDIL: discriminators, demo)


class Trainer(NamedTuple):
    cfg: Any
    sac: SAC
    env: Any
    init: Callable           # key -> TrainState (jitted)
    prefill: Callable        # TrainState -> TrainState (jitted, donated)
    train_chunk: Callable    # TrainState -> (TrainState, metrics) (jitted, donated)
    evaluate: Callable       # (TrainState, key) -> dict of [episodes] arrays (jitted)


def reduce_chunk_metrics(ms: dict, infos) -> dict:
    """Means over a chunk's stacked per-step metrics, plus the return of finished episodes."""
    out = {k: jnp.mean(v) for k, v in ms.items()}
    n_done = jnp.sum(infos.done)
    out["train/episodes"] = n_done
    out["train/return"] = jnp.where(n_done > 0, jnp.sum(infos.finished_return) / jnp.maximum(n_done, 1),
                                    jnp.nan)
    return out


def make_base(cfg, env=None):
    """Static pieces shared by every trainer: env, batched env, SAC, prefill, evaluator."""
    env = make_env(cfg.env) if env is None else env
    benv = BatchedEnv(env, cfg.num_envs, cfg.episode_length)
    sac = SAC(cfg, benv.obs_size, benv.action_size)
    prefill_scan = make_prefill(benv, sac.act, cfg.warmup_iterations)
    return env, benv, sac, prefill_scan


def init_base(cfg, benv: BatchedEnv, sac: SAC, key, extra_hparams=None, extra=None) -> TrainState:
    k_sac, k_env, k_train = jax.random.split(key, 3)
    return TrainState(
        sac=sac.init(k_sac),
        buffer=buffer_lib.init(cfg.buffer_size, benv.obs_size, benv.action_size),
        env_state=benv.reset(k_env), key=k_train, env_steps=jnp.int32(0), grad_steps=jnp.int32(0),
        hparams={**SAC.hparams(cfg), **(extra_hparams or {})}, extra=extra)


def prefill_fn(cfg, prefill_scan):
    def prefill(state: TrainState) -> TrainState:
        key, k_prefill = jax.random.split(state.key)
        env_state, buf = prefill_scan(state.sac.actor_params, state.env_state, state.buffer, k_prefill)
        return state.replace(env_state=env_state, buffer=buf, key=key,
                             env_steps=state.env_steps + cfg.warmup_iterations * cfg.num_envs)
    return prefill


def make_sac_trainer(cfg, env=None) -> Trainer:
    """Plain SAC on the environment's ground-truth reward (used to train experts)."""
    env, benv, sac, prefill_scan = make_base(cfg, env)
    G, B, K = cfg.updates_per_iteration, cfg.batch_size, cfg.iterations_per_chunk

    def train_step(state: TrainState, _):
        key, k_env, k_update = jax.random.split(state.key, 3)
        env_state, buf, _, info = env_step_insert(benv, sac.act, state.sac.actor_params,
                                                  state.env_state, state.buffer, k_env)

        def one_update(sac_state, k):
            k_batch, k_sac = jax.random.split(k)
            batch = buffer_lib.sample(buf, k_batch, B)          # leaves [B, ...]
            return sac.update(sac_state, batch, k_sac, state.hparams)

        sac_state, ms = jax.lax.scan(one_update, state.sac, jax.random.split(k_update, G))
        state = state.replace(sac=sac_state, buffer=buf, env_state=env_state, key=key,
                              env_steps=state.env_steps + cfg.num_envs, grad_steps=state.grad_steps + G)
        return state, ({k: jnp.mean(v) for k, v in ms.items()}, info)

    def train_chunk(state: TrainState):
        state, (ms, infos) = jax.lax.scan(train_step, state, None, length=K)
        return state, reduce_chunk_metrics(ms, infos)

    evaluator = make_evaluator(env, cfg.eval_episodes, cfg.episode_length, sac.act_deterministic)

    def evaluate(state: TrainState, key):
        return evaluator(state.sac.actor_params, key)

    return Trainer(
        cfg=cfg, sac=sac, env=env,
        init=jax.jit(lambda key: init_base(cfg, benv, sac, key)),
        prefill=jax.jit(prefill_fn(cfg, prefill_scan), donate_argnums=0),
        train_chunk=jax.jit(train_chunk, donate_argnums=0),
        evaluate=jax.jit(evaluate))
