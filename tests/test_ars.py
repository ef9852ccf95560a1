"""The ARS expert (tdil_jax.experts.ars, tdil_jax.expert_ars): statistics, masking after termination,
learning on a task a linear policy solves, and the CLI's resume and collection."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.experts.ars import ARS, ARSConfig, ObsStats, act, policy_params
from tdil_jax.envs import make_env
from tdil_jax.envs.probe import _ProbeBase
from tdil_jax.expert_ars import main, make_config
from tdil_jax.agent.rollout import collect_episodes
from tdil_jax.config.validation import ConfigError


class Tracking(_ProbeBase):
    """obs = a target t drawn in [-1, 1]^2 at reset (and kept); reward = 1 - |a - t / 2|^2.
    The best policy is linear, a = t / 2, worth 1 per step."""

    obs_dim = act_dim = 2

    def reset(self, rng):
        t = jax.random.uniform(rng, (2,), minval=-1.0, maxval=1.0)
        return self.reset_to(t, jnp.zeros((0,)))

    def reset_to(self, qpos, qvel):
        return self._state(qpos, qvel, qpos, 0.0, 0.0)

    def step(self, state, action):
        t, qvel = state.pipeline_state
        return self._state(t, qvel, t, 1.0 - jnp.sum((action - 0.5 * t) ** 2), 0.0)


class Clock(_ProbeBase):
    """obs = 0 always; reward = 1 - (a - sin(2 pi t / 4))^2 at step t: only a policy with a clock
    (phase_harmonics) earns the best, 1 per step."""

    obs_dim = act_dim = 1

    def reset(self, rng):
        return self.reset_to(jnp.zeros(1), jnp.zeros((0,)))

    def reset_to(self, qpos, qvel):
        return self._state(qpos, qvel, jnp.zeros(1), 0.0, 0.0)

    def step(self, state, action):
        t, qvel = state.pipeline_state
        r = 1.0 - jnp.sum((action - jnp.sin(2 * jnp.pi * t / 4)) ** 2)
        return self._state(t + 1, qvel, jnp.zeros(1), r, 0.0)


def test_obs_stats_merge_matches_numpy():
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, (n, 4)) for n in (1, 7, 50)]
    s = ObsStats.zeros(4)
    assert np.all(np.asarray(s.std()) == 1.0)   # nothing seen yet: identity normalisation
    for x in parts:
        s = s.merge(float(len(x)), jnp.asarray(x.sum(0)), jnp.asarray((x ** 2).sum(0)))
    allx = np.concatenate(parts)
    np.testing.assert_allclose(s.mean, allx.mean(0), rtol=1e-5)
    np.testing.assert_allclose(s.std(), allx.std(0), rtol=1e-4)


def test_rollout_stops_counting_at_termination():
    # probe_const: reward 1 then terminated, every episode; a 5-step horizon counts one step
    env = make_env("probe_const")
    cfg = ARSConfig(env="probe_const", num_directions=2, top_directions=1, episode_length=5, reward_shift=0.25)
    ars = ARS(env, cfg, 1, 1)
    st = ars.init(jax.random.PRNGKey(0))
    w = jnp.zeros((3, 1, 1))
    shifted, ret, length, (cnt, tot, _) = ars._rollout(w, policy_params(st.weights, st.stats),
                                                      jax.random.split(jax.random.PRNGKey(1), 3), shift=0.25)
    np.testing.assert_allclose(ret, 1.0)
    np.testing.assert_allclose(shifted, 0.75)
    np.testing.assert_allclose(length, 1.0)
    assert float(cnt) == 3.0


def test_training_episodes_run_in_the_train_env():
    # train_terminate=false: training rollouts in an env that runs on (probe_discount), the
    # evaluation in the task's own (probe_const, one step)
    cfg = ARSConfig(env="probe_const", num_directions=2, top_directions=1, episode_length=5,
                    reward_shift=0.0, eval_episodes=2, train_terminate=False)
    ars = ARS(make_env("probe_const"), cfg, 1, 1, train_env=make_env("probe_discount"))
    st, m = ars.step(ars.init(jax.random.PRNGKey(0)))
    assert float(m["train/length"]) == 5.0 and float(m["train/return"]) == 5.0
    _, e = ars.evaluate(st, jax.random.PRNGKey(1))
    assert float(e["eval/length"]) == 1.0 and float(e["eval/return"]) == 1.0


@pytest.fixture(scope="module")
def tracking():
    cfg = ARSConfig(env="tracking", num_directions=8, top_directions=4, step_size=0.05, noise=0.05,
                    reward_shift=0.0, episode_length=4, eval_episodes=16)
    return ARS(Tracking(), cfg, 2, 2)


def test_ars_learns_a_linear_task(tracking):
    st = tracking.init(jax.random.PRNGKey(0))
    st, e0 = tracking.evaluate(st, jax.random.PRNGKey(7))
    for _ in range(60):
        st, m = tracking.step(st)
    st, e1 = tracking.evaluate(st, jax.random.PRNGKey(7))
    # zero policy: 4 (1 - E|t/2|^2) = 4 (1 - 1/6); the best: 4
    np.testing.assert_allclose(e0["eval/return"], 4 * (1 - 1 / 6), atol=0.15)
    assert float(e1["eval/return"]) > 3.9, e1
    assert int(st.iteration) == 60 and float(st.env_steps) == 60 * 16 * 4
    # the best-evaluated policy is kept
    assert float(st.best_return) == pytest.approx(float(e1["eval/return"]))


def test_collected_demo_uses_the_evaluated_policy(tracking):
    """`act` (demo collection) and the rollout inside `step` / `evaluate` are one policy."""
    st = tracking.init(jax.random.PRNGKey(0))
    for _ in range(5):
        st, _ = tracking.step(st)
    params = policy_params(st.weights, st.stats)
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    _, ret, _, _ = tracking._rollout(jnp.broadcast_to(st.weights, (3, 2, 2)), params, keys)
    eps = collect_episodes(tracking.env, act, params, list(keys), 4)
    np.testing.assert_allclose([e["reward"].sum() for e in eps], ret, rtol=1e-5)


def test_training_env_shaping_replaces_the_action_cost_only():
    assert make_env("hopper", ctrl_cost_weight=0.0)._ctrl_cost_weight == 0.0
    assert make_env("hopper")._ctrl_cost_weight == 1e-3
    assert ARSConfig(train_ctrl_cost=0.05).shapes_training and not ARSConfig().shapes_training


def test_config_is_validated():
    assert make_config("ant").shapes_training   # the ant preset trains with a cut action cost
    with pytest.raises(ConfigError, match="top_directions"):
        ARSConfig(num_directions=4, top_directions=8)
    with pytest.raises(ConfigError, match="step_size"):
        ARSConfig(step_size=0.0)


def test_cli_resumes_collects_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "ars"
    base = ["--env", "point", "--quiet", "--set", "eval_every=3", "--set", "num_directions=4",
            "--set", "top_directions=2"]
    assert main(base + ["--iterations", "4", "--out", str(out)]) == 0
    assert main(["--resume", str(out), "--iterations", "7", "--collect", "2", "--quiet"]) == 0
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    # the resume restarts from the checkpoint at iteration 4 (the last one): no row twice
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4, 5, 6, 7]
    assert all("eval/return" in rows[i - 1] for i in (3, 4, 6, 7))
    summary = json.loads((out / "report.json").read_text())
    assert summary["iterations"] == 7 and (out / "learning_curve.png").is_file()
    d = demos.load(out / "demo_point.npz", num_demos=2, obs_size=2, action_size=2)
    assert d.num_episodes == 2 and np.all(d.episode_length == 50)
    meta = json.loads((out / "demo_point.json").read_text())
    assert meta["expert_eval_return"] == pytest.approx(summary["best_eval_return"])
    assert meta["xla_flags"] == os.environ.get("XLA_FLAGS", "")  # a replay is exact only under the same flags
    # a fork carries the parent's state, curve and clock into a new directory with new settings
    fork = tmp_path / "fork"
    (out / "report.json").unlink()  # as after a killed session: the clock comes from the rows
    assert main(["--fork", str(out), "--out", str(fork), "--set", "step_size=0.2", "--iterations", "9",
                 "--quiet"]) == 0
    cfg = json.loads((fork / "config.json").read_text())
    assert cfg["config"]["step_size"] == 0.2 and cfg["forked_from"]["iteration"] == 7
    assert cfg["forked_from"]["config"]["step_size"] == make_config("point").step_size == 0.05
    frows = [json.loads(l) for l in (fork / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in frows] == list(range(1, 10)) and frows[:7] == rows
    assert frows[7]["time_s"] >= rows[-1]["time_s"] > 0
    assert json.loads((out / "metrics.jsonl").read_text().splitlines()[-1])["iteration"] == 7  # parent untouched
    capsys.readouterr()
    for argv, what in ((base + ["--out", str(out)], "already holds a run"),
                       (["--fork", str(out)], "--fork needs --out"),
                       (["--fork", str(out), "--out", str(tmp_path / "f2"), "--set", "phase_harmonics=1"],
                        "expected FIELD=VALUE"),
                       (["--resume", str(fork), "--fork", str(out)], "drop --set / --out / --fork"),
                       (["--fork", str(out), "--out", str(fork)], "already holds a run"),
                       (["--env", "point", "--set", "bogus=1", "--out", str(tmp_path / "b")], "bogus"),
                       (["--env", "point", "--set", "noise=x", "--out", str(tmp_path / "b")], "not a number"),
                       (["--env", "humanoid", "--out", str(tmp_path / "b")], "no preset"),
                       (["--env", "point", "--set", "train_terminate=maybe", "--out", str(tmp_path / "b")],
                        "true or false"),
                       (["--env", "point", "--set", "train_terminate=false", "--out", str(tmp_path / "b")],
                        "no unhealthy termination"),
                       (["--env", "point", "--set", "train_ctrl_cost=0.1", "--out", str(tmp_path / "b")],
                        "no ctrl_cost_weight"),
                       (["--resume", str(tmp_path / "none")], "not an ARS run directory")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert what in err and len(err.splitlines()) == 1, err


def test_phase_features_learn_a_gait_clock_and_collect_with_the_same_clock():
    cfg = ARSConfig(env="clock", num_directions=8, top_directions=4, step_size=0.05, noise=0.05,
                    reward_shift=0.0, episode_length=8, eval_episodes=2, phase_harmonics=1, phase_period=4)
    ars = ARS(Clock(), cfg, 1, 1)
    st = ars.init(jax.random.PRNGKey(0))
    assert st.weights.shape == (1, 3)
    st, e0 = ars.evaluate(st, jax.random.PRNGKey(1))
    np.testing.assert_allclose(e0["eval/return"], 4.0, atol=1e-5)   # zero policy: 8 - sum sin^2
    for _ in range(40):
        st, _ = ars.step(st)
    st, e1 = ars.evaluate(st, jax.random.PRNGKey(1))
    assert float(e1["eval/return"]) > 7.8, e1
    params = ars.params(st.weights, st.stats)
    eps = collect_episodes(ars.env, act, params, [jax.random.PRNGKey(2)], 8, timed=True)
    np.testing.assert_allclose(eps[0]["reward"].sum(), e1["eval/return"], rtol=1e-5)
