"""Closed-form tests of the transition/GAIL discriminator losses and the reward paths."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax.agent import discriminator as D
from tdil_jax.agent import rewards as R
from tdil_jax.agent.networks import PairDiscriminator

sp = lambda x: np.log1p(np.exp(x))


def const_logit(c):
    return lambda params, x, y: jnp.full(x.shape[:-1], c)


@pytest.mark.parametrize("c", [-1.5, 0.0, 2.0])
@pytest.mark.parametrize("alpha", [0.5, 0.99])
def test_td_loss_closed_form(c, alpha):
    obs = jnp.arange(12.0).reshape(4, 3)
    nxt = obs + 100.0
    loss, m = D.td_loss(const_logit(c), None, obs, nxt, alpha, hard_negatives=True)
    want = (alpha * sp(-c) + (1 - alpha) * sp(c) + 1.0 * sp(c)) / 3.0
    np.testing.assert_allclose(loss, want, rtol=1e-6)
    loss2, _ = D.td_loss(const_logit(c), None, obs, nxt, alpha, hard_negatives=False)
    np.testing.assert_allclose(loss2, (alpha * sp(-c) + (1 - alpha) * sp(c)) / 2.0, rtol=1e-6)
    assert float(m["td/acc_pos"]) == float(c > 0) and float(m["td/acc_hard"]) == float(c < 0)


def test_negatives_are_what_spec_says():
    obs = jnp.arange(10.0).reshape(5, 2)
    nxt = obs + 0.5
    xs, ys, kinds = D.td_pairs(obs, nxt, hard_negatives=True)
    assert kinds == [0, 1, 2]
    np.testing.assert_array_equal(xs[0], obs) and np.testing.assert_array_equal(ys[0], nxt)
    # easy: s with the next state of another transition of the batch (rolled by one), never its own
    np.testing.assert_array_equal(xs[1], obs)
    np.testing.assert_array_equal(ys[1], np.roll(np.asarray(nxt), 1, axis=0))
    assert not np.any(np.all(np.asarray(ys[1]) == np.asarray(nxt), axis=-1))
    # hard: reversed pairs (s', s)
    np.testing.assert_array_equal(xs[2], nxt) and np.testing.assert_array_equal(ys[2], obs)


def test_oracle_discriminator_scores_perfectly():
    # logit > 0 exactly when y = x + 1 (the dynamics of this batch)
    oracle = lambda p, x, y: jnp.where(jnp.all(jnp.abs(y - x - 1.0) < 1e-6, -1), 10.0, -10.0)
    obs = jax.random.normal(jax.random.PRNGKey(0), (16, 3))
    _, m = D.td_loss(oracle, None, obs, obs + 1.0, 0.99)
    for k in ("td/acc_pos", "td/acc_easy", "td/acc_hard"):
        assert float(m[k]) == 1.0


def test_gail_loss_closed_form():
    ce, ca = 1.0, -0.5
    logit = lambda p, s, a: jnp.where(s[..., 0] > 0, ce, ca)
    es, ea = jnp.ones((3, 2)), jnp.zeros((3, 1))
    as_, aa = -jnp.ones((5, 2)), jnp.zeros((5, 1))
    loss, m = D.gail_loss(logit, None, es, ea, as_, aa)
    np.testing.assert_allclose(loss, 0.5 * (sp(-ce) + sp(ca)), rtol=1e-6)
    assert float(m["gail/acc"]) == 1.0


def test_target_update_rate():
    p = {"w": jnp.ones(3)}
    t = {"w": jnp.zeros(3)}
    np.testing.assert_allclose(D.target_update(p, t, 1e-4)["w"], 1e-4, rtol=1e-6)


@pytest.fixture(scope="module")
def disc():
    net = PairDiscriminator((16, 16, 16))
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 5)), jnp.zeros((1, 5)))
    # non-trivial biases, so the split path's bias handling is exercised
    params = jax.tree_util.tree_map(lambda x: x + 0.1 * jax.random.normal(jax.random.PRNGKey(1), x.shape),
                                    params)
    return net, params


def test_hard_accuracy_is_logged_but_not_trained_without_hard_negatives(disc):
    """The paper's accuracy-without-HN figure needs acc_hard of a D trained without them: the
    reversed pairs are evaluated (same accuracy as with them) but carry no gradient."""
    net, params = disc
    obs = jax.random.normal(jax.random.PRNGKey(1), (16, 5))
    nxt = obs + 0.3 * jax.random.normal(jax.random.PRNGKey(2), (16, 5))
    grad = jax.jit(jax.value_and_grad(lambda p, hard: D.td_loss(net.apply, p, obs, nxt, 0.9, hard), has_aux=True),
                   static_argnums=1)
    (_, with_hn), _ = grad(params, True)
    (loss, m), g = grad(params, False)
    assert set(m) == set(with_hn) == {"td/loss", "td/acc_pos", "td/acc_easy", "td/acc_hard"}
    assert float(m["td/acc_hard"]) == float(with_hn["td/acc_hard"])
    # the gradient is that of the 2B-sample loss alone
    def two_sets(p):
        lp, le = net.apply(p, obs, nxt), net.apply(p, obs, jnp.roll(nxt, 1, axis=0))
        return jnp.mean(jnp.concatenate([0.9 * jax.nn.softplus(-lp), 0.1 * jax.nn.softplus(le)]))
    want_loss, want_g = jax.jit(jax.value_and_grad(two_sets))(params)
    np.testing.assert_allclose(loss, want_loss, rtol=1e-6)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-8), g, want_g)


def test_reward_equals_explicit_double_loop(disc):
    net, params = disc
    k1, k2 = jax.random.split(jax.random.PRNGKey(2))
    nxt = jax.random.normal(k1, (6, 5))
    expert = jax.random.normal(k2, (7, 5))
    want = np.zeros(6)
    for b in range(6):
        for j in range(7):
            want[b] += float(jax.nn.sigmoid(net.apply(params, nxt[b][None], expert[j][None]))[0])
    got = R.tdil_reward(net.apply, params, nxt, expert, "faithful")
    np.testing.assert_allclose(got, want, rtol=1e-5)
    split = R.tdil_reward(net.apply, params, nxt, expert, "split")
    np.testing.assert_allclose(split, want, rtol=1e-5)        # algebraic rewrite: fp32 rounding
    bf16 = R.tdil_reward(net.apply, params, nxt, expert, "split_bf16")
    np.testing.assert_allclose(bf16, want, rtol=2e-2)         # stated bf16 tolerance: 2 %
    with pytest.raises(ValueError, match="unknown reward path"):
        R.tdil_reward(net.apply, params, nxt, expert, "fast")


def test_reward_paths_agree_on_larger_random_input(disc):
    net, params = disc
    for seed in range(3):
        k1, k2 = jax.random.split(jax.random.PRNGKey(10 + seed))
        nxt, expert = 3 * jax.random.normal(k1, (64, 5)), 3 * jax.random.normal(k2, (200, 5))
        f = R.tdil_reward(net.apply, params, nxt, expert, "faithful")
        s = R.tdil_reward(net.apply, params, nxt, expert, "split")
        rel = float(jnp.linalg.norm(s - f) / jnp.linalg.norm(f))
        assert rel < 1e-5


def test_aggregate_filter_and_gail_reward():
    np.testing.assert_allclose(R.aggregate(jnp.array([1.0]), jnp.array([10.0]), 0.9), [1.9], rtol=1e-6)
    m = R.actor_filter_mask(jnp.array([1.0, 19.0, 21.0]), jnp.array([1.0, 3.0]), 10.0)
    np.testing.assert_array_equal(m, [1.0, 1.0, 0.0])
    r = R.gail_reward(lambda p, s, a: jnp.zeros(s.shape[0]), None, jnp.ones((2, 1)), jnp.ones((2, 1)))
    np.testing.assert_allclose(r, 0.5)
