"""Evaluation as the paper runs it on Adroit, for any env: random-action steps at the start of
each episode and a success rate where the env reports `state.metrics["success"]`."""


import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.envs import probe
from tdil_jax.run.metrics import SUCCESS_KEY, eval_row
from tdil_jax.run.results import run_entry
from tdil_jax.agent.rollout import make_evaluator
from tdil_jax.run.results import update_selection

GOAL = jnp.asarray(probe.PointMass.goal)


class Flagged(probe.PointMass):
    """PointMass whose reward is 1 for a non-zero action (it counts them) and whose per-step
    success is "within 0.2 of the goal"."""

    def reset(self, rng):
        return super().reset(rng).replace(metrics={"success": jnp.zeros(())})

    def step(self, state, action):
        s = super().step(state, action)
        near = jnp.linalg.norm(s.obs - GOAL) < 0.2
        return s.replace(reward=jnp.any(action != 0).astype(jnp.float32),
                         metrics={"success": near.astype(jnp.float32)})


def still(params, obs):
    return jnp.zeros_like(obs)


def seek(params, obs):
    return jnp.clip((GOAL - obs) * 5.0, -1.0, 1.0)


def test_random_steps_take_random_actions_then_the_policy():
    ev = jax.jit(make_evaluator(Flagged(), 4, 10, still, random_steps=3))(None, jax.random.PRNGKey(0))
    np.testing.assert_array_equal(ev["return"], 3.0)  # only the 3 random steps act
    np.testing.assert_array_equal(ev["success"], 0.0)


def test_success_is_any_step_of_the_episode():
    ev = jax.jit(make_evaluator(Flagged(), 4, 40, seek, random_steps=5))(None, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(ev["success"], 1.0)
    # 8 steps at 0.1 per axis cannot reach within 0.2 of the goal from [-1, 0]^2
    ev = jax.jit(make_evaluator(Flagged(), 4, 8, seek))(None, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(ev["success"], 0.0)


def test_without_random_steps_or_success_evaluation_is_unchanged():
    """Envs without a success signal get the same keys as before, and random_steps=0 the same
    episodes as a step-by-step rollout from reset(split(key, E)) (the reset stream is untouched)."""
    env, key, E, T = probe.PointMass(), jax.random.PRNGKey(2), 3, 6
    ev = jax.jit(make_evaluator(env, E, T, seek))(None, key)
    assert set(ev) == {"return", "length", "score"}
    for i, k in enumerate(jax.random.split(key, E)):
        s, ret = env.reset(k), 0.0
        for _ in range(T):
            s = env.step(s, seek(None, s.obs))
            ret += float(s.reward)
        np.testing.assert_allclose(ev["return"][i], ret, rtol=1e-5)


def test_success_rate_is_logged_selected_and_summarised():
    evs = [{"return": np.array([1.0, 3.0]), "length": np.array([5.0, 5.0]), "success": np.array([0.0, 1.0])},
           {"return": np.array([4.0, 4.0]), "length": np.array([5.0, 5.0]), "success": np.array([1.0, 1.0])},
           {"return": np.array([2.0, 2.0]), "length": np.array([5.0, 5.0]), "success": np.array([0.0, 0.0])}]
    selection = {}
    for i, ev in enumerate(evs):
        row = {"env_steps": 100 * (i + 1), **eval_row(ev)}
        kinds = update_selection(selection, row)
    assert row[SUCCESS_KEY] == 0.0 and kinds == ["last"]   # no score: never a blind model
    s = run_entry(selection, None)
    assert (s["final_return"], s["final_success_rate"]) == (2.0, 0.0)
    assert (s["oracle_return"], s["oracle_success_rate"], s["oracle_env_steps"]) == (4.0, 1.0, 200)
    assert s["blind_success_rate"] is None
    # an env without success: no success keys anywhere
    row = {"env_steps": 1, **eval_row({"return": np.ones(2), "length": np.ones(2)})}
    selection = {}
    assert update_selection(selection, row) == ["oracle", "last"]
    assert SUCCESS_KEY not in row and not any("success" in k for k in run_entry(selection, None))


class Walking(probe.PointMass):
    """PointMass that reports brax's `x_position` metric (0 at reset) and ends an episode
    once x passes 0."""

    def reset(self, rng):
        return super().reset(rng).replace(metrics={"x_position": jnp.zeros(())})

    def step(self, state, action):
        s = super().step(state, action)
        return s.replace(done=(s.obs[0] > 0.0).astype(jnp.float32), metrics={"x_position": s.obs[0]})


def test_forward_is_x_at_each_episodes_last_step():
    """The standing-still check's distance: x where each episode ended (its terminating step),
    not where the env drifted afterwards; logged as eval/forward beside eval/length."""
    env, key, E, T = Walking(), jax.random.PRNGKey(3), 3, 40
    ev = jax.jit(make_evaluator(env, E, T, seek))(None, key)
    for i, k in enumerate(jax.random.split(key, E)):
        s, x, n = env.reset(k), None, 0
        while n < T:
            s = env.step(s, seek(None, s.obs))
            x, n = float(s.obs[0]), n + 1
            if float(s.done) > 0.5:
                break
        assert 0 < n < T and ev["length"][i] == n
        np.testing.assert_allclose(ev["forward"][i], x, rtol=1e-6)
    row = eval_row({**ev, "p/return": ev["return"], "p/length": ev["length"], "p/forward": ev["forward"]})
    assert row["eval/forward"] == row["eval/p/forward"] == float(np.mean(ev["forward"]))
