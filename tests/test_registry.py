"""A learner defined outside the package (here, in this file) registers one `Algorithm` and the
generic programs do the rest: `train` trains, checkpoints and resumes it, `evaluate` rebuilds
what its selected models keep and scores them for blind selection (issue 31)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from tdil_jax.config import algorithms
from tdil_jax import demos
from tdil_jax.config import ConfigError, make_config
from tdil_jax.agent.rollout import make_config_evaluator
from tdil_jax.agent.trainer import build_trainer, make_base, sac_update

from conftest import tiny_cli


@struct.dataclass
class GoalState:
    goal: jax.Array   # [obs]: the demo's mean next state


def goal_scorer(cfg, obs_size, action_size):
    """Blind selection's score of a state: exp(-|s' - goal|^2), the goal kept with the model."""
    def score(params, next_obs):
        return jnp.exp(-jnp.sum((next_obs - params[0]) ** 2, axis=-1))

    return score, lambda selected, demo_next: (selected["goal"],)


_compiled = {}   # config -> trainer: the test's runs share one compiled program


def make_goal_trainer(cfg, demo, env=None):
    """SAC on the env's reward that keeps the demo's mean next state with each selected model."""
    if cfg in _compiled:
        return _compiled[cfg]
    env, benv, sac = make_base(cfg, env)
    goal, demo_next = jnp.mean(jnp.asarray(demo.next_obs), axis=0), jnp.asarray(demo.next_obs)
    score, params_of = goal_scorer(cfg, benv.obs_size, benv.action_size)
    evaluator = make_config_evaluator(cfg, env, sac.act_deterministic, score_fn=score)

    def evaluate(state, key):
        p = params_of({"goal": state.extra.goal}, demo_next)
        return {**evaluator(state.sac.actor_params, key, p), "expert_score": jnp.sum(score(p, demo_next))}

    _compiled[cfg] = build_trainer(cfg, env, benv, sac, sac_update(sac, cfg.batch_size), "sac",
                                   init_extra=lambda k: GoalState(goal), evaluate=evaluate,
                                   keep=lambda t: {"goal": t.goal})
    return _compiled[cfg]


algorithms.register(algorithms.Algorithm(
    "goal", make_goal_trainer, learner="sac", scorer=goal_scorer,
    rebuild=lambda cfg, obs_size, action_size: {"goal": jnp.zeros(obs_size)},
    plot_keys=("train/return",), progress=(("r", "train/return"),)))


def _rows(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_a_registered_learner_trains_resumes_and_evaluates(tmp_path, point_demo_path, capsys):
    from tdil_jax.run.rundir import RunDir
    from tdil_jax import evaluate, train

    with pytest.raises(ConfigError, match="unknown algorithm.*goal"):   # the registry is the list
        make_config("point", {"algo": "gaol"})
    run = tmp_path / "run"
    # stopped after its first chunk (an evaluation, a checkpoint), then resumed by the train command line
    assert train.main(["--env", "point", "--algo", "goal", "--quiet", "--demo", str(point_demo_path), "--steps",
                       "528", *tiny_cli(), "--out", str(run), "--time-limit", "0.001"]) == 0, capsys.readouterr().err
    assert [r["env_steps"] for r in _rows(run)] == [328]
    assert train.main(["--resume", str(run), "--quiet"]) == 0, capsys.readouterr().err
    assert len(_compiled) == 1   # the resumed run's config is the first run's
    assert [r["env_steps"] for r in _rows(run)] == [328, 528]
    assert all(np.isfinite(r["critic_loss"]) and r["eval/relative_reward"] > 0 for r in _rows(run))
    summary = json.loads((run / "report.json").read_text())
    (entry,) = summary["runs"]
    assert summary["algo"] == "goal" and summary["env_steps"] == 528 and entry["blind_return"] is not None
    assert (run / "learning_curve.png").is_file() and (run / "best_blind").is_dir()

    # evaluate rebuilds what the selected model keeps (its goal) and scores it blind
    cfg = RunDir(run).config()
    _, params, step = evaluate.load_selected(RunDir(run), "blind", cfg, 2, 2)
    np.testing.assert_allclose(params["goal"], demos.load_for(cfg)[1].next_obs.mean(0), rtol=1e-6)
    assert step == entry["blind_env_steps"]
    out = tmp_path / "eval.json"
    assert evaluate.main([str(run), "--which", "blind", "--episodes", "2", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["env_steps"] == step and 0 < res["relative_reward"] and np.isfinite(res["relative_reward"])
    # a learner without a score has no blind model to evaluate
    algorithms.register(dataclasses.replace(algorithms.get("goal"), scorer=None))
    try:
        assert evaluate.main([str(run), "--which", "blind"]) == 2
        assert "no blind selection" in capsys.readouterr().err
    finally:
        algorithms.register(dataclasses.replace(algorithms.get("goal"), scorer=goal_scorer))
