"""Every demo shipped in tdil_jax/demos loads, fits its environment and re-simulates."""

import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.envs import BatchedEnv, make_env
from tdil_jax.agent.rollout import replay

SHIPPED = demos.shipped()
RESIM_STEPS = 20


def test_replay_reproduces_a_recorded_episode(point_demo_path):
    d = demos.load(point_demo_path, num_demos=3)
    e = d.episode(1)
    next_obs, reward = replay(make_env("point"), e["init_qpos"], e["init_qvel"], e["action"], e["init_task"])
    np.testing.assert_allclose(next_obs, e["next_obs"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(reward, e["reward"], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_demo_is_consistent(name):
    env = make_env(name)
    b = BatchedEnv(env, 1, 1000)
    d = demos.load(name, num_demos=3, obs_size=b.obs_size, action_size=b.action_size)
    assert d.num_episodes == 3
    for i in range(3):
        e = d.episode(i)
        np.testing.assert_array_equal(e["obs"][1:], e["next_obs"][:-1])
        np.testing.assert_allclose(d.metadata["episode_returns"][i], e["reward"].sum(), rtol=1e-5)
        # the first steps re-simulated on this machine (CPU) from the recorded initial state;
        # tolerance for CPU vs GPU float32 numerics over 20 steps of contact dynamics
        nxt, _ = replay(env, e["init_qpos"], e["init_qvel"], e["action"][:RESIM_STEPS], e["init_task"])
        np.testing.assert_allclose(nxt, e["next_obs"][:RESIM_STEPS], rtol=1e-2, atol=1e-2)
