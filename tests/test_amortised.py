"""Amortised relabelling (relabel_every > 0): rewards stored at insert time and refreshed
over the whole buffer from D_hat every K iterations, tested against the per-batch path."""

import jax
import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.run.batching import make_batched
from tdil_jax.agent.tdil import TDIL, make_tdil_trainer
from tdil_jax.agent.trainer import iterations_done

from conftest import tiny_tdil


@pytest.fixture(scope="module")
def pair(point_demo_path):
    """Per-batch and amortised (K = 1) trainers with D_hat frozen at its init (disc_tau ~ 0):
    then both must compute the same rewards, so the same training, up to fp32 rounding."""
    demo = demos.load(point_demo_path, 1)
    out = {}
    for k in (0, 1):
        cfg = tiny_tdil(relabel_every=k, disc_tau=1e-30, reward_path="split")
        tr = make_tdil_trainer(cfg, demo)
        s, m = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(3))))
        out[k] = (cfg, tr, jax.device_get(s), jax.device_get(m))
    return out


def test_amortised_equals_per_batch_when_d_hat_is_frozen(pair):
    (_, _, s0, m0), (_, _, s1, m1) = pair[0], pair[1]
    np.testing.assert_allclose(m1["reward/agent"], m0["reward/agent"], rtol=1e-4)
    np.testing.assert_allclose(m1["reward/expert"], m0["reward/expert"], rtol=1e-4)
    for a, b in zip(jax.tree_util.tree_leaves(s0.sac.actor_params), jax.tree_util.tree_leaves(s1.sac.actor_params)):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-5)


def test_stored_rewards_are_r_tdil_of_d_hat(pair):
    cfg, tr, s, _ = pair[1]
    tdil = TDIL(cfg, tr.sac.obs_size, tr.sac.action_size)
    n = int(s.buffer.size)
    want = np.asarray(tdil.tdil_reward(s.extra, s.buffer.data.next_obs[:n]))
    np.testing.assert_allclose(s.buffer.data.reward[:n], want, rtol=1e-5)
    np.testing.assert_allclose(s.extra.expert_reward, tdil.tdil_reward(s.extra, s.extra.expert.next_obs), rtol=1e-5)
    assert int(iterations_done(cfg, s.env_steps)) == cfg.iterations_per_chunk


def test_relabel_covers_the_filled_part_only(pair):
    cfg, tr, s, _ = pair[1]
    tdil = TDIL(cfg, tr.sac.obs_size, tr.sac.action_size)
    buf = s.buffer.replace(size=np.int32(37))
    _, relabelled = jax.jit(lambda t, b: tdil.relabel(t, b, block=16))(s.extra, buf)
    r = np.asarray(relabelled.data.reward)
    np.testing.assert_allclose(r[:37], tdil.tdil_reward(s.extra, buf.data.next_obs[:37]), rtol=1e-5)
    assert np.all(r[37:] == 0)


def test_relabel_blocks_bound_the_pairs_and_do_not_change_the_rewards(pair):
    """Any block size gives the same rewards; the default block holds RELABEL_PAIRS pairs,
    so a long demo gets short blocks (the peak memory of a relabel is one block's)."""
    from tdil_jax.agent.tdil import RELABEL_PAIRS
    cfg, tr, s, _ = pair[1]
    tdil = TDIL(cfg, tr.sac.obs_size, tr.sac.action_size)
    assert tdil.relabel_block(1000) == RELABEL_PAIRS // 1000 and tdil.relabel_block(10 ** 9) == 1
    x = s.buffer.data.next_obs[:50]
    want = np.asarray(tdil.tdil_reward(s.extra, x))
    f = jax.jit(tdil.blocked_reward, static_argnames="block")
    for block in (1, 7, 64):
        np.testing.assert_allclose(f(s.extra, x, None, 43, block=block), np.where(np.arange(50) < 43, want, 0),
                                   rtol=1e-5, atol=1e-6)


def _relabel_conds(closed):
    """The `cond` equations anywhere in a jaxpr whose branch runs a while loop: TDIL's
    relabel (a fori loop over the buffer's filled blocks) under its every-K-iterations cond."""
    found, todo = 0, [closed.jaxpr]
    while todo:
        jx = todo.pop()
        for e in jx.eqns:
            subs = [q for v in e.params.values() for q in (v if isinstance(v, (list, tuple)) else [v])
                    if hasattr(q, "eqns") or hasattr(q, "jaxpr")]
            subs = [q.jaxpr if hasattr(q, "jaxpr") else q for q in subs]
            if e.primitive.name == "cond" and any("while[" in str(b) for b in subs):
                found += 1
            todo.extend(subs)
    return found


def test_batched_relabel_stays_a_branch_and_equals_the_single_run(pair):
    """Under the sweep's vmap the relabel's `lax.cond` must stay a cond (a batched predicate
    turns it into a select that relabels the whole buffer every iteration, for every run),
    and run 0 of a 2-run program is the single run with the same key (to fp32 rounding: a
    batched matmul may sum in another order, and 50 Adam steps carry it)."""
    _, tr, s1, _ = pair[1]
    bt = make_batched(tr, 2)
    states = bt.prefill(bt.init(jax.numpy.stack([jax.random.PRNGKey(3), jax.random.PRNGKey(4)])))
    assert _relabel_conds(jax.make_jaxpr(tr.train_chunk)(jax.tree.map(lambda x: x[0], states))) == 1
    assert _relabel_conds(jax.make_jaxpr(bt.train_chunk)(states)) == 1, "the relabel cond became a select"
    states, _ = jax.device_get(bt.train_chunk(states))
    for a, b in zip(jax.tree_util.tree_leaves(s1), jax.tree_util.tree_leaves(jax.tree.map(lambda x: x[0], states))):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-4)
