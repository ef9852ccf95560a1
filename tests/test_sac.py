"""SAC on probe environments with closed-form answers; determinism; no retracing."""

import jax
import numpy as np
import pytest

from tdil_jax.agent.trainer import make_sac_trainer

from conftest import tiny


def train(cfg, chunks):
    tr = make_sac_trainer(cfg)
    s = tr.prefill(tr.init(jax.random.PRNGKey(cfg.seed)))
    for _ in range(chunks):
        s, m = tr.train_chunk(s)
    return tr, s, jax.device_get(m)


def q_values(tr, s, obs, act):
    return np.asarray(tr.sac.critic.apply(s.sac.critic_params, obs, act))


@pytest.fixture(scope="module")
def const_run():
    return train(tiny("probe_const", episode_length=10), chunks=3)


def test_one_step_probe_q_is_one(const_run):
    tr, s, m = const_run
    acts = np.linspace(-0.9, 0.9, 7)[:, None]
    q = q_values(tr, s, np.ones((7, 1)), acts)
    np.testing.assert_allclose(q, 1.0, atol=0.05)
    assert m["train/return"] == 1.0


def test_truncation_bootstraps_discounted_probe():
    # reward 1 forever, cut every 5 steps by the time limit: Q = 1 / (1 - gamma) = 2 everywhere
    # a vanishing, frozen temperature removes the entropy bonus from the soft Q
    tr, s, _ = train(tiny("probe_discount", episode_length=5, gamma=0.5, tau=0.05, init_alpha=1e-4,
                          alpha_lr=1e-12), chunks=5)
    q = q_values(tr, s, np.ones((5, 1)), np.linspace(-0.9, 0.9, 5)[:, None])
    np.testing.assert_allclose(q, 2.0, atol=0.1)


def test_actor_finds_best_action():
    tr, s, _ = train(tiny("probe_action", episode_length=10), chunks=6)
    a = np.asarray(tr.sac.act_deterministic(s.sac.actor_params, np.ones((1, 1))))
    np.testing.assert_allclose(a, 0.5, atol=0.1)


def test_same_seed_same_params_other_seed_differs(const_run):
    tr, s, _ = const_run
    _, s2, _ = train(tiny("probe_const", episode_length=10), chunks=3)
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), s.sac, s2.sac)
    assert all(jax.tree_util.tree_leaves(same))
    s3 = tr.init(jax.random.PRNGKey(1))
    s0 = tr.init(jax.random.PRNGKey(0))
    flat = lambda t: np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(t)])
    assert not np.array_equal(flat(s3.sac.actor_params), flat(s0.sac.actor_params))
    assert not np.array_equal(flat(s3.sac.critic_params), flat(s0.sac.critic_params))


def test_chunks_traced_once(const_run):
    tr, s, _ = const_run
    for _ in range(2):
        s, _ = tr.train_chunk(s)
    assert tr.train_chunk._cache_size() == 1


def test_uniform_warmup_fills_the_buffer_with_uniform_actions():
    """warmup_actions=uniform: the warm-up's actions are uniform in [-1, 1] (mean ~0, variance
    ~1/3), not the initial policy's; the default keeps the policy's."""
    from tdil_jax.config import make_config
    from tdil_jax.agent.trainer import make_sac_trainer

    def warm_actions(kind):
        cfg = make_config("point", {"warmup_actions": kind, "warmup_steps": 2000, "num_envs": 4,
                                    "buffer_size": 4000, "hidden_sizes": (8,)})
        tr = make_sac_trainer(cfg)
        s = tr.prefill(tr.init(jax.random.PRNGKey(0)))
        return np.asarray(s.buffer.data.action[: int(s.buffer.size)])

    a = warm_actions("uniform")
    assert a.shape[0] == 2000 and a.min() >= -1 and a.max() <= 1
    np.testing.assert_allclose(a.var(0), 1 / 3, atol=0.03)
    np.testing.assert_allclose(a.mean(0), 0.0, atol=0.05)
    assert abs(float(warm_actions("policy").var(0).mean()) - 1 / 3) > 0.03
