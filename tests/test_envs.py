import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax.envs import KNOWN_ENVS, BatchedEnv, UnknownEnvError, env_kwargs, make_env

from conftest import FAST_COMPILE


def test_unknown_env_lists_known_names():
    with pytest.raises(UnknownEnvError, match="known: hopper, walker2d, halfcheetah, ant, humanoid"):
        make_env("hoper")


@pytest.mark.parametrize("name,obs,act", [("hopper", 11, 3), ("walker2d", 17, 6), ("halfcheetah", 17, 6),
                                          ("ant", 27, 8), ("humanoid", 244, 17)])
def test_mjx_sizes_and_settings(name, obs, act):
    env = make_env(name)
    assert env.backend == "mjx"
    b = BatchedEnv(env, 2, 1000)
    assert (b.obs_size, b.action_size) == (obs, act)
    want = {"hopper": False, "walker2d": False, "ant": True, "humanoid": True}.get(name)
    if want is not None:
        assert env._terminate_when_unhealthy is want
        assert env_kwargs(name)["terminate_when_unhealthy"] is want


def test_registry_has_cheap_env():
    assert "point" in KNOWN_ENVS and make_env("point").observation_size == 2


def test_truncation_keeps_true_next_obs_and_flags():
    b = BatchedEnv(make_env("point"), 3, episode_length=3)
    step = jax.jit(b.step)
    s = b.reset(jax.random.PRNGKey(0))
    a = jnp.ones((3, 2))
    for t in range(3):
        s_next, tr, info = step(s, a, jax.random.PRNGKey(t + 1))
        np.testing.assert_allclose(tr.obs, s.obs)
        np.testing.assert_allclose(tr.next_obs, np.asarray(s.obs) + 0.1, rtol=1e-6)  # true s'
        assert not np.any(tr.terminated)
        assert np.all(tr.truncated == (t == 2)) and np.all(info.done == (t == 2))
        s = s_next
    # after the truncation every env was reset: obs is a fresh start in [-1, 0]^2, not s' of the last step
    assert np.all(np.asarray(s.obs) <= 0.0) and np.all(np.asarray(s.t) == 0)
    assert not np.allclose(tr.next_obs, s.obs)
    np.testing.assert_allclose(info.finished_return, np.asarray(s_next.ep_return) * 0 + info.finished_return)


def test_termination_flag_is_not_truncation():
    b = BatchedEnv(make_env("probe_const"), 2, episode_length=10)
    s = b.reset(jax.random.PRNGKey(0))
    s, tr, info = jax.jit(b.step)(s, jnp.zeros((2, 1)), jax.random.PRNGKey(1))
    assert np.all(tr.terminated) and not np.any(tr.truncated)
    np.testing.assert_allclose(info.finished_return, 1.0)
    assert np.all(np.asarray(s.t) == 0) and np.all(np.asarray(s.ep_return) == 0)


def test_hopper_auto_reset_keeps_true_next_obs():
    b = BatchedEnv(make_env("hopper"), 2, episode_length=2)
    key, a = jax.random.PRNGKey(0), 0.5 * jnp.ones((2, 3))
    s = jax.jit(b.reset).lower(key).compile(FAST_COMPILE)(key)
    step = jax.jit(b.step).lower(s, a, key).compile(FAST_COMPILE)
    s1, tr1, _ = step(s, a, jax.random.PRNGKey(1))
    s2, tr2, info = step(s1, a, jax.random.PRNGKey(2))
    assert np.all(tr2.truncated) and not np.any(tr2.terminated)
    np.testing.assert_allclose(tr2.obs, tr1.next_obs)
    # the recorded s' is the stepped state, not the reset one: the same step from s1 with the
    # episode clock wound back (no time limit, so no reset) gives the reference (one compile)
    _, ref, _ = step(s1.replace(t=jnp.zeros_like(s1.t)), a, jax.random.PRNGKey(2))
    assert not np.any(ref.truncated)
    np.testing.assert_allclose(tr2.next_obs, ref.next_obs, rtol=1e-5, atol=1e-6)
    assert not np.allclose(tr2.next_obs, s2.obs)
    assert np.all(np.asarray(s2.t) == 0)


def test_train_terminate_false_trains_on_a_non_terminating_env_and_evaluates_on_the_task():
    """`train_terminate=false` (an expert's shaping for ant / humanoid): the batched training
    env runs on when the body is unhealthy, the evaluation env is the task's; refused for an
    env without unhealthy termination."""
    from tdil_jax.config import ConfigError, make_config
    from tdil_jax.agent.trainer import make_base

    env, benv, _ = make_base(make_config("ant", {"train_terminate": False, "num_envs": 2}))
    assert env._terminate_when_unhealthy and not benv.env._terminate_when_unhealthy
    _, same, _ = make_base(make_config("ant", {"num_envs": 2}), env)
    assert same.env is env
    with pytest.raises(ConfigError, match="train_terminate.*hopper has no unhealthy termination"):
        make_config("hopper", {"train_terminate": False})
    with pytest.raises(UnknownEnvError, match="no unhealthy termination"):
        make_env("halfcheetah", terminate=False)


def test_unhealthy_termination_switches_hopper_training_and_evaluation_forms():
    """`unhealthy_termination`: "train" ends hopper's training episodes when unhealthy and
    evaluates on the task's running-on form; "train+eval" ends both; the demo check and the
    reset-noise protocol use the evaluation form; envs without a health condition refuse it."""
    from tdil_jax.config import ConfigError, make_config
    from tdil_jax.envs import task_env
    from tdil_jax.agent.trainer import make_base
    from tdil_jax.agent.rollout import protocol_envs
    from tdil_jax.envs.protocols import parse_all

    base = {"num_envs": 2}
    env, benv, _ = make_base(make_config("hopper", base))
    assert not env._terminate_when_unhealthy and benv.env is env
    env, benv, _ = make_base(make_config("hopper", {**base, "unhealthy_termination": "train"}))
    assert not env._terminate_when_unhealthy and benv.env._terminate_when_unhealthy
    cfg = make_config("hopper", {**base, "unhealthy_termination": "train+eval"})
    env, benv, _ = make_base(cfg)
    assert env._terminate_when_unhealthy and benv.env is env
    assert task_env(cfg)._terminate_when_unhealthy
    (noisy,) = protocol_envs(cfg, parse_all(["reset_noise:0.05"], cfg.episode_length)).values()
    assert noisy._terminate_when_unhealthy and noisy._reset_noise_scale == 0.05
    with pytest.raises(ConfigError, match="unhealthy_termination.*halfcheetah has no health condition"):
        make_config("halfcheetah", {"unhealthy_termination": "train"})
    with pytest.raises(ConfigError, match="unhealthy_termination.*known: task, train, train\\+eval"):
        make_config("hopper", {"unhealthy_termination": "sometimes"})
    with pytest.raises(ConfigError, match="unhealthy_termination.*set one"):
        make_config("ant", {"unhealthy_termination": "train", "train_terminate": False})
    with pytest.raises(UnknownEnvError, match="no health condition"):
        make_env("halfcheetah", terminate=True)
