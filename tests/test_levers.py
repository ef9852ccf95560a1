"""The levers beyond the paper (issue 28): each does what it says, in one compiled program
with the rest. Off, the program is the paper's bit for bit (tests/test_reference_streams.py
pins that: its configs have every lever off)."""

import jax
import numpy as np
import pytest

from tdil_jax import batching, demos, sweep_spec
from tdil_jax.config import ConfigError
from tdil_jax.tdil import make_tdil_trainer

from conftest import tiny_tdil


@pytest.fixture(scope="module")
def lever_runs(point_demo_path):
    """One chunk of 2 runs in one program: every lever on in run 1, off (switch values 0 / -1)
    in run 0, BC inside the actor step in both."""
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    cfg = tiny_tdil(bc_in_actor=True, fixed_alpha=0.05, relative_reward=1.0, q_norm=2.5, q_start=1e9)
    bt = batching.make_batched(make_tdil_trainer(cfg, demo), 2)
    states = bt.prefill(bt.init(batching.seed_keys([0, 0])))
    for field, values in (("fixed_alpha", [-1.0, 0.05]), ("relative_reward", [0.0, 1.0]), ("q_norm", [0.0, 2.5]),
                          ("q_start", [0.0, 1e9])):
        states = sweep_spec.apply_sweep(states, field, values)
    states, m = bt.train_chunk(states)
    return cfg, jax.device_get(m)


def test_levers_act_per_run_in_one_program(lever_runs):
    _, m = lever_runs
    alpha, r_exp = np.asarray(m["alpha"]), np.asarray(m["reward/expert"])   # [runs, iterations]
    np.testing.assert_allclose(alpha[1], 0.05, rtol=1e-6)                   # fixed alpha
    assert not np.allclose(alpha[0], 0.05)                                   # learned alpha
    np.testing.assert_allclose(r_exp[1], 1.0, rtol=1e-5)   # relative reward: the expert batch's mean is 1
    assert not np.allclose(r_exp[0], 1.0)                                   # the raw sum
    assert np.all(np.isfinite(m["bc_mse"])) and "bc_mse" in m                # BC inside the actor step
    assert np.all(np.isfinite(m["actor_loss"]))
    q_on = np.asarray(m["actor_q_on"])
    assert np.all(q_on[0] == 1.0) and np.all(q_on[1] == 0.0)               # the q_start gate


def test_q_start_gate_removes_the_critic_from_the_actor_loss():
    """With the gate at 0 the actor loss is alpha log pi alone: another critic gives the same
    loss; with the gate at 1 it does not."""
    from tdil_jax.sac import SAC

    cfg = tiny_tdil()
    sac = SAC(cfg, 2, 2)
    s0, s1 = sac.init(jax.random.PRNGKey(0)), sac.init(jax.random.PRNGKey(1))
    obs, key = jax.random.normal(jax.random.PRNGKey(2), (8, 2)), jax.random.PRNGKey(3)

    def loss(critic, gate):
        return sac.actor_loss(s0.actor_params, critic, 0.3, obs, key, None, q_weight=gate)[0]

    np.testing.assert_allclose(loss(s0.critic_params, 0.0), loss(s1.critic_params, 0.0), rtol=1e-6)
    assert abs(float(loss(s0.critic_params, 1.0)) - float(loss(s1.critic_params, 1.0))) > 1e-4


def test_lever_values_are_validated():
    for kw, msg in ((dict(q_norm=-1.0), "q_norm"), (dict(relative_reward=-0.5), "relative_reward"),
                    (dict(fixed_alpha=0.0), "fixed_alpha"), (dict(q_start=-1.0), "q_start")):
        with pytest.raises(ConfigError, match=msg):
            tiny_tdil(**kw)
