"""The train-state pytree, the `Trainer` bundle of jitted functions, and plain SAC on the
environment's own reward (the expert trainer's learner).

Shape of a run: `init(key)` -> `prefill(state)` (a scan of warm-up env steps) -> repeated
`train_chunk(state)` = `lax.scan` of `train_step` over K iterations, jitted once with the
state donated. One iteration = one step of `num_envs` environments + insert, then
G = updates_per_env_step x num_envs gradient updates (an inner scan).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.config import hparams as hparams_lib
from tdil_jax.envs import BatchedEnv, EnvState, make_env, task_env, train_terminate
from tdil_jax.config.hparams import Hparams
from tdil_jax.agent.rollout import make_config_evaluator, make_env_step, make_prefill
from tdil_jax.agent.sac import SAC, SACState


@struct.dataclass
class TrainState:
    sac: SACState
    buffer: buffer_lib.BufferState
    env_state: EnvState
    key: jax.Array           # raw uint32 PRNG key: the training stream
    env_steps: jax.Array     # int32, environment steps taken (all envs)
    grad_steps: jax.Array    # int32, gradient updates done
    hparams: Hparams         # the dynamic coefficients the learner reads (tdil_jax/config/hparams.py)
    extra: Any = None        # algorithm-specific state (TDIL: discriminators, demo)


class Trainer(NamedTuple):
    cfg: Any
    sac: SAC
    env: Any
    init: Callable           # key -> TrainState (jitted)
    prefill: Callable        # TrainState -> TrainState (jitted, donated)
    train_chunk: Callable    # TrainState -> (TrainState, metrics) (jitted, donated)
    evaluate: Callable       # (TrainState, key) -> dict of [episodes] arrays (jitted)
    # (TrainState, first_iteration) -> (TrainState, metrics), not jitted: the chunk with its
    # iteration index passed in, so a batched trainer can pass it unbatched (see batching.make_batched)
    train_chunk_from: Optional[Callable] = None
    # TrainState -> dict: what a selected model keeps, the actor ("actor") and whatever the
    # algorithm scores it with; plain attribute access, so it reads batched states alike
    selected: Callable = lambda state: {"actor": state.sac.actor_params}


def reduce_chunk_metrics(ms: dict, infos) -> dict:
    """Means over a chunk's stacked per-step metrics, plus the return of finished episodes."""
    out = {k: jnp.mean(v) for k, v in ms.items()}
    n_done = jnp.sum(infos.done)
    out["train/episodes"] = n_done
    out["train/return"] = jnp.where(n_done > 0, jnp.sum(infos.finished_return) / jnp.maximum(n_done, 1),
                                    jnp.nan)
    return out


def make_base(cfg, env=None):
    """Static pieces shared by every trainer: env (the task's: evaluation), batched env
    (training; without unhealthy termination under `train_terminate=false`, with it under
    `unhealthy_termination`), SAC."""
    env = task_env(cfg) if env is None else env
    form = train_terminate(cfg)
    train_env = env if form is None or cfg.unhealthy_termination == "train+eval" else make_env(cfg.env, terminate=form)
    benv = BatchedEnv(train_env, cfg.num_envs, cfg.episode_length)
    sac = SAC(cfg, benv.obs_size, benv.action_size)
    return env, benv, sac


def init_base(cfg, benv: BatchedEnv, sac: SAC, key, hparams: Hparams, extra=None) -> TrainState:
    k_sac, k_env, k_train = jax.random.split(key, 3)
    return TrainState(
        sac=sac.init(k_sac),
        buffer=buffer_lib.init(cfg.buffer_size, benv.obs_size, benv.action_size, cfg.num_envs),
        env_state=benv.reset(k_env), key=k_train, env_steps=jnp.int32(0), grad_steps=jnp.int32(0),
        hparams=hparams, extra=extra)


class UpdateCarry(NamedTuple):
    """What one gradient update reads and writes: the carry of the scan of G updates."""
    sac: SACState
    extra: Any                        # the algorithm's state (`TrainState.extra`)
    buffer: buffer_lib.BufferState    # read only: the replay buffer after this iteration's insert
    hparams: Hparams                  # read only


# update(carry, key) -> (carry, metrics): one gradient update of an off-policy learner; G of
# them follow each env step.
UpdateFn = Callable[[UpdateCarry, jax.Array], tuple[UpdateCarry, dict]]


def build_trainer(cfg, env, benv: BatchedEnv, sac: SAC, update: UpdateFn, learner: str, *,
                  init_extra: Optional[Callable] = None,
                  on_transition: Optional[Callable] = None, on_iteration: Optional[Callable] = None,
                  evaluate: Optional[Callable] = None, keep: Optional[Callable] = None) -> Trainer:
    """The jitted functions of an off-policy learner on `benv`.

    One iteration (`train_step`): step every env with the stochastic policy (through
    `on_transition`, see `rollout.make_env_step`) and insert; then G = updates_per_iteration
    calls of `update` in an inner scan. `train_chunk` scans K iterations, jitted once with
    the state donated; `prefill` is the warm-up scan. `learner` (a `config.LEARNERS` name)
    picks the coefficients of `TrainState.hparams` (`hparams.build`). `init_extra(key)` builds
    the algorithm's own state (`TrainState.extra`); `evaluate(state, key)` defaults to plain
    deterministic episodes. `on_iteration(extra, buffer, hparams, iteration) -> (extra, buffer)`
    if given runs after the insert and before the updates of every training iteration (TDIL's
    amortised relabelling of the buffer); `iteration` counts training iterations from 0 and
    is unbatched under the sweep's vmap, so a `lax.cond` on it stays a branch there instead
    of becoming a select that runs both sides for every run. `keep(extra) -> dict` names the
    algorithm's params that a selected model keeps beside the actor (`Trainer.selected`)."""
    G, K = cfg.updates_per_iteration, cfg.iterations_per_chunk
    hparams = hparams_lib.build(cfg, learner)
    env_step = make_env_step(benv, sac.act, on_transition)
    warmup_act = sac.act if cfg.warmup_actions == "policy" else uniform_actions(benv.action_size)
    warmup = make_prefill(make_env_step(benv, warmup_act, on_transition), cfg.warmup_iterations)

    def train_step(state: TrainState, iteration):
        key, k_env, k_update = jax.random.split(state.key, 3)
        env_state, buf, extra, _, info = env_step(state.sac.actor_params, state.env_state, state.buffer,
                                                  state.extra, state.hparams, k_env)
        if on_iteration is not None:
            extra, buf = on_iteration(extra, buf, state.hparams, iteration)
        carry, ms = jax.lax.scan(update, UpdateCarry(state.sac, extra, buf, state.hparams),
                                 jax.random.split(k_update, G))
        state = state.replace(sac=carry.sac, extra=carry.extra, buffer=buf, env_state=env_state, key=key,
                              env_steps=state.env_steps + cfg.num_envs, grad_steps=state.grad_steps + G)
        return state, ({k: jnp.mean(v) for k, v in ms.items()}, info)

    def train_chunk_from(state: TrainState, first_iteration):
        iterations = first_iteration + jnp.arange(K, dtype=jnp.int32)
        state, (ms, infos) = jax.lax.scan(train_step, state, iterations)
        return state, reduce_chunk_metrics(ms, infos)

    def train_chunk(state: TrainState):
        return train_chunk_from(state, iterations_done(cfg, state.env_steps))

    def prefill(state: TrainState) -> TrainState:
        key, k_prefill = jax.random.split(state.key)
        env_state, buf, extra = warmup(state.sac.actor_params, state.env_state, state.buffer, state.extra,
                                       state.hparams, k_prefill)
        return state.replace(env_state=env_state, buffer=buf, extra=extra, key=key,
                             env_steps=state.env_steps + cfg.warmup_iterations * cfg.num_envs)

    def init(key):
        if init_extra is None:
            return init_base(cfg, benv, sac, key, hparams)
        k_base, k_extra = jax.random.split(key)
        return init_base(cfg, benv, sac, k_base, hparams, extra=init_extra(k_extra))

    if evaluate is None:
        evaluator = make_config_evaluator(cfg, env, sac.act_deterministic)

        def evaluate(state: TrainState, key):
            return evaluator(state.sac.actor_params, key)

    return Trainer(cfg=cfg, sac=sac, env=env, init=jax.jit(init),
                   prefill=jax.jit(prefill, donate_argnums=0),
                   train_chunk=jax.jit(train_chunk, donate_argnums=0), evaluate=jax.jit(evaluate),
                   train_chunk_from=train_chunk_from,
                   **({} if keep is None else {"selected": lambda state: {"actor": state.sac.actor_params,
                                                                         **keep(state.extra)}}))


def uniform_actions(action_size: int):
    """act(params, obs, key) -> uniform random actions in [-1, 1] (`warmup_actions="uniform"`)."""

    def act(params, obs, key):
        return jax.random.uniform(key, obs.shape[:-1] + (action_size,), minval=-1.0, maxval=1.0)

    return act


def iterations_done(cfg, env_steps):
    """Training iterations done so far (warm-up excluded), from the env-step counter."""
    return (env_steps - cfg.warmup_iterations * cfg.num_envs) // cfg.num_envs


def sac_update(sac: SAC, batch_size: int) -> UpdateFn:
    """One SAC update on a replay batch with the rewards stored in the buffer."""

    def update(c: UpdateCarry, k):
        k_batch, k_sac = jax.random.split(k)
        sac_state, m = sac.update(c.sac, buffer_lib.sample(c.buffer, k_batch, batch_size), k_sac, c.hparams)
        return c._replace(sac=sac_state), m

    return update


def make_sac_trainer(cfg, env=None) -> Trainer:
    """Plain SAC on the environment's ground-truth reward (used to train experts)."""
    env, benv, sac = make_base(cfg, env)
    return build_trainer(cfg, env, benv, sac, sac_update(sac, cfg.batch_size), "sac")
