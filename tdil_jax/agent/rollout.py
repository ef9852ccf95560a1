"""Acting in batched environments: one step with insert, the warm-up prefill, evaluation
episodes and demo collection. Pure functions built by factories over static things."""

from __future__ import annotations

import functools

from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.envs import BatchedEnv


def sim_state(inner) -> tuple[jax.Array, jax.Array]:
    """(qpos, qvel) of a brax state: MJX data for physics envs, the tuple for probe envs."""
    ps = inner.pipeline_state
    if isinstance(ps, tuple):
        return ps
    return ps.qpos, ps.qvel  # brax's MJX pipeline state is an mjx.Data too (its q, qd are these)


def make_env_step(benv: BatchedEnv, act_fn, on_transition: Optional[Callable] = None):
    """One step of every env with `act_fn(params, obs, key)`, then the replay insert.

    `on_transition(extra, transition, hparams) -> (extra, transition)` if given runs between
    the step and the insert: learners whose reward is computed online (PWIL) write it into
    the transition there, so the buffer never holds the environment's reward for them.
    Returns step(actor_params, env_state, buf, extra, hparams, key)
        -> (env_state, buf, extra, transition, info)."""

    def step(actor_params, env_state, buf, extra, hparams, key):
        k_act, k_env = jax.random.split(key)
        action = act_fn(actor_params, env_state.obs, k_act)
        env_state, tr, info = benv.step(env_state, action, k_env)
        if on_transition is not None:
            extra, tr = on_transition(extra, tr, hparams)
        return env_state, buffer_lib.insert(buf, tr), extra, tr, info

    return step


def make_prefill(env_step, iterations: int):
    """A scan of `iterations` steps of `env_step` (see `make_env_step`), no updates: the warm-up."""

    def prefill(actor_params, env_state, buf, extra, hparams, key):
        def body(carry, k):
            env_state, buf, extra = carry
            env_state, buf, extra, _, info = env_step(actor_params, env_state, buf, extra, hparams, k)
            return (env_state, buf, extra), info

        (env_state, buf, extra), _ = jax.lax.scan(body, (env_state, buf, extra),
                                                  jax.random.split(key, iterations))
        return env_state, buf, extra

    return prefill


RANDOM_ACTIONS = 0x4A4D  # fold_in tag of the evaluation's random-action stream


def make_evaluator(env, episodes: int, episode_length: int, policy_fn,
                   score_fn: Optional[Callable] = None, random_steps: int = 0, protocols=(),
                   reset_envs: Optional[dict] = None):
    """Deterministic evaluation: `episodes` episodes in parallel, each up to `episode_length`.

    `policy_fn(actor_params, obs) -> action`. `score_fn(score_params, next_obs [E, obs]) -> [E]`
    if given is summed along each episode (for the blind-selection relative reward). The
    first `random_steps` steps of every episode take uniform random actions in [-1, 1] (the
    paper's Adroit protocol: 5), drawn from a stream of their own so the resets are those of
    `random_steps=0`. An env that reports a per-step `state.metrics["success"]` also gets
    `success` [E]: 1 where an episode succeeded at any of its steps.
    `protocols` (tdil_jax.envs.protocols.Protocol) add the same episodes under each perturbation,
    from the same reset keys: `random_start:K` takes K random first steps instead of
    `random_steps`; `reset_noise:S` resets with `reset_envs[p.name]`, the env built with that
    noise scale (`protocol_envs`). They report `<name>/return`, `<name>/length` (and
    `<name>/success`), no score. An env that reports `state.metrics["x_position"]` (brax's
    locomotion tasks: the torso's x, 0 at reset) also gets `forward` [E]: x at each episode's
    last step, how far it went (with `length`, the standing-still check: long and not forward).
    Returns evaluate(actor_params, key, score_params=None) -> dict of [E] arrays.
    """
    step = jax.vmap(env.step)

    def run(reset_env, n_random, actor_params, key, score_params, with_score: bool):
        state = jax.vmap(reset_env.reset)(jax.random.split(key, episodes))
        zeros = jnp.zeros((episodes,))
        has_success = "success" in state.metrics  # static: the env's metrics are a fixed dict
        has_x = "x_position" in state.metrics
        if n_random:
            shape = (n_random, episodes, env.action_size)
            noise = jax.random.uniform(jax.random.fold_in(key, RANDOM_ACTIONS), shape, minval=-1.0, maxval=1.0)

        def body(carry, t):
            state, alive, ret, score, length, success, x = carry
            action = policy_fn(actor_params, state.obs)
            if n_random:
                action = jnp.where(t < n_random, noise[jnp.minimum(t, n_random - 1)], action)
            nxt = step(state, action)
            ret = ret + alive * nxt.reward
            if with_score:
                score = score + alive * score_fn(score_params, nxt.obs)
            if has_success:
                success = jnp.maximum(success, alive * nxt.metrics["success"])
            if has_x:
                x = jnp.where(alive > 0, nxt.metrics["x_position"], x)
            length = length + alive
            alive = alive * (1.0 - (nxt.done > 0.5))
            return (nxt, alive, ret, score, length, success, x), None

        carry = (state, jnp.ones((episodes,)), zeros, zeros, zeros, zeros, zeros)
        (_, _, ret, score, length, success, x), _ = jax.lax.scan(body, carry, jnp.arange(episode_length))
        out = {"return": ret, "length": length, "score": score}
        if has_success:
            out["success"] = success
        if has_x:
            out["forward"] = x
        return out

    def evaluate(actor_params, key, score_params=None):
        out = run(env, random_steps, actor_params, key, score_params, score_fn is not None)
        for p in protocols:
            if p.kind == "random_start":
                res = run(env, int(p.value), actor_params, key, None, False)
            else:
                res = run(reset_envs[p.name], random_steps, actor_params, key, None, False)
            out.update({f"{p.name}/{k}": v for k, v in res.items() if k != "score"})
        return out

    return evaluate


def protocol_envs(cfg, protocols) -> dict:
    """name -> the env each `reset_noise` protocol resets with (the run's task env at that noise scale)."""
    from tdil_jax.envs import task_env

    return {p.name: task_env(cfg, reset_noise_scale=p.value) for p in protocols if p.kind == "reset_noise"}


def make_config_evaluator(cfg, env, policy_fn, score_fn: Optional[Callable] = None, protocols=None,
                          episodes: Optional[int] = None):
    """`make_evaluator` with a run's settings: its episodes, length, random first steps and
    evaluation protocols (`cfg.eval_protocols`, or `protocols` given as strings)."""
    from tdil_jax.envs.protocols import parse_all

    ps = parse_all(cfg.eval_protocols if protocols is None else protocols, cfg.episode_length)
    return make_evaluator(env, cfg.eval_episodes if episodes is None else episodes, cfg.episode_length,
                          policy_fn, score_fn=score_fn, random_steps=cfg.eval_random_steps, protocols=ps,
                          reset_envs=protocol_envs(cfg, ps))


def collect_episodes(env, policy_fn, actor_params, keys, episode_length: int, timed: bool = False) -> list[dict]:
    """Runs one deterministic episode per key and returns them as demo-ready dicts.

    Each episode stops at its first termination or at `episode_length` (then truncated).
    `timed`: the policy is `policy_fn(params, obs, t)` with t the step of the episode."""

    @jax.jit
    def run(key):
        state = env.reset(key)
        qpos, qvel = sim_state(state)
        task = task_params(env, state)

        def body(state, t):
            action = (policy_fn(actor_params, state.obs, t) if timed
                      else policy_fn(actor_params, state.obs))
            nxt = env.step(state, action)
            return nxt, (state.obs, action, nxt.reward, nxt.obs, nxt.done > 0.5)

        _, traj = jax.lax.scan(body, state, jnp.arange(episode_length))
        return qpos, qvel, task, traj

    episodes = []
    for key in keys:
        qpos, qvel, task, (obs, action, reward, next_obs, term) = jax.device_get(run(key))
        term = np.asarray(term)
        n = int(np.argmax(term)) + 1 if term.any() else episode_length
        truncated = np.zeros(n, bool)
        truncated[-1] = not term[n - 1]
        episodes.append({
            "obs": np.asarray(obs[:n], np.float32), "action": np.asarray(action[:n], np.float32),
            "reward": np.asarray(reward[:n], np.float32),
            "next_obs": np.asarray(next_obs[:n], np.float32),
            "terminated": term[:n].astype(bool), "truncated": truncated,
            "init_qpos": np.asarray(qpos, np.float32).reshape(-1),
            "init_qvel": np.asarray(qvel, np.float32).reshape(-1),
            "init_task": np.asarray(task, np.float32).reshape(-1),
        })
    return episodes


def task_params(env, state) -> jax.Array:
    """What `env.reset` drew beyond the simulator state (the door's position: `init_task` of a
    demo); empty for envs that draw nothing else."""
    f = getattr(env, "task_params", None)
    return jnp.zeros((0,), jnp.float32) if f is None else f(state)


def start_state(env, qpos, qvel, task=None):
    """The env state a recorded episode began in: its (qpos, qvel) and, where the env draws
    more at reset (the door's position), its `task_params`."""
    state = env.reset(jax.random.PRNGKey(0))
    state = state.replace(pipeline_state=env.pipeline_init(qpos, qvel))
    if task is not None and np.size(task):
        state = env.with_task_params(state, jnp.asarray(task))
    return state


def replay(env, qpos, qvel, actions, task=None):
    """Re-simulates a recorded episode from its initial state (`start_state`) with its actions.

    Returns (next_obs [T, obs], reward [T]) for comparison with the recorded ones. The jitted
    replay is kept per env, so the episodes of one demo compile once."""
    task = jnp.zeros((0,), jnp.float32) if task is None else jnp.asarray(task, jnp.float32)
    return _replay_fn(env)(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actions), task)


@functools.lru_cache(maxsize=8)
def _replay_fn(env):
    def run(qpos, qvel, actions, task):
        def body(state, a):
            nxt = env.step(state, a)
            return nxt, (nxt.obs, nxt.reward)

        return jax.lax.scan(body, start_state(env, qpos, qvel, task), actions)[1]

    return jax.jit(run)


def rollout_sim_states(env, policy_fn, actor_params, key, episode_length: int):
    """One deterministic episode: (qpos [T+1, nq], qvel [T+1, nv], reward [T], done [T])."""
    def run(key):
        state = env.reset(key)

        def body(state, _):
            nxt = env.step(state, policy_fn(actor_params, state.obs))
            q, qd = sim_state(nxt)
            return nxt, (q, qd, nxt.reward, nxt.done > 0.5)

        q0, qd0 = sim_state(state)
        _, (q, qd, r, d) = jax.lax.scan(body, state, None, length=episode_length)
        return (jnp.concatenate([q0[None], q]), jnp.concatenate([qd0[None], qd]), r, d)

    return jax.device_get(jax.jit(run)(key))
