"""Multi-step expert proximity (docs/MULTISTEP.md): episode-aware k-step pairs from the
replay buffer, the config, bit-exactness of k = {1} against one-step TDIL, and the
multi-head trainer as one traced-once program with per-run weights."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax.agent import buffer
from tdil_jax.run import results, sweep_spec
from tdil_jax.config import ConfigError, default_multistep_weights
from tdil_jax.envs import BatchedEnv, make_env
from tdil_jax.agent.rollout import make_env_step
from tdil_jax.agent.tdil import make_tdil_trainer
from tdil_jax.envs.types import Transition

from conftest import tiny_cli, tiny_tdil
from test_tdil import callback_primitives

sample_k = jax.jit(buffer.sample_k_step, static_argnums=(2, 3))
insert = jax.jit(buffer.insert)


# --- k-step pairs ------------------------------------------------------------------------

def synthetic_stream(num_envs, iterations, seed=0, p_end=0.2):
    """Rows as the trainer inserts them: obs = (env, episode, t, row), next_obs = (env,
    episode, t + 1, row); episodes end (terminated or truncated) at random steps."""
    rng = np.random.default_rng(seed)
    episode, t = np.arange(num_envs) * 1000, np.zeros(num_envs, int)
    batches = []
    for it in range(iterations):
        row = it * num_envs + np.arange(num_envs)
        end = rng.random(num_envs) < p_end
        term = end & (rng.random(num_envs) < 0.5)
        obs = np.stack([np.arange(num_envs), episode, t, row], -1).astype(np.float32)
        nxt = np.stack([np.arange(num_envs), episode, t + 1, row], -1).astype(np.float32)
        batches.append(Transition(obs=jnp.asarray(obs), action=jnp.zeros((num_envs, 1)),
                                  reward=jnp.zeros(num_envs), next_obs=jnp.asarray(nxt),
                                  terminated=jnp.asarray(term), truncated=jnp.asarray(end & ~term)))
        episode, t = np.where(end, episode + 1, episode), np.where(end, 0, t + 1)
    return batches


@pytest.mark.parametrize("capacity,iterations", [(400, 30), (203, 150)])  # not full; wrapped, 203 % 3 != 0
def test_k_step_pairs_stay_in_one_episode_of_one_env(capacity, iterations):
    E, k = 3, 4
    buf = buffer.init(capacity, 4, 1, E)
    for b in synthetic_stream(E, iterations):
        buf = insert(buf, b)
    p = jax.device_get(sample_k(buf, jax.random.PRNGKey(1), 20000, k))
    s, e, i = p.obs, p.next_obs, p.steps
    assert np.all(s[:, 0] == e[:, 0])                      # one environment
    assert np.all(s[:, 1] == e[:, 1])                      # one episode
    np.testing.assert_array_equal(e[:, 2] - s[:, 2], i)    # i steps apart
    np.testing.assert_array_equal(e[:, 3] - s[:, 3], (i - 1) * E)
    written = iterations * E
    assert s[:, 3].min() >= written - min(written, capacity)  # never an overwritten row
    assert set(np.unique(i)) == set(range(1, k + 1))
    # cut short exactly where the episode (or the buffer) begins: i = min(drawn, t + 1, rows)
    oldest = written - min(written, capacity)
    longest = np.minimum(e[:, 2], 1 + (e[:, 3] - oldest) // E)
    assert np.all(i <= np.minimum(longest, k)) and np.any(i < k)
    # the end row is the one `sample` draws from the same key: k = 1 is the one-step batch
    one = jax.device_get(sample_k(buf, jax.random.PRNGKey(1), 20000, 1))
    plain = buffer.sample(buf, jax.random.split(jax.random.PRNGKey(1))[0], 20000)
    np.testing.assert_array_equal(one.next_obs, plain.next_obs)
    np.testing.assert_array_equal(one.obs, plain.obs)
    assert np.all(one.steps == 1)


def test_k_step_chains_are_contiguous_across_auto_resets():
    """A real batched env (point) with 5-step episodes, a wrapped buffer: every chain's
    transitions follow each other (next_obs of one is obs of the next), which fails across
    an auto-reset (a fresh start is not the true next obs) or between two envs."""
    E, k, cap = 4, 4, 4 * 37 + 2
    benv = BatchedEnv(make_env("point"), E, episode_length=5)
    step = make_env_step(benv, lambda p, obs, key: jax.random.uniform(key, obs.shape, minval=-1, maxval=1))

    @jax.jit
    def fill(key):
        def body(carry, k_):
            es, b, _ = step(None, *carry, None, None, k_)[:3]
            return (es, b), None
        (_, b), _ = jax.lax.scan(body, (benv.reset(key), buffer.init(cap, 2, 2, E)), jax.random.split(key, 60))
        return b

    buf = fill(jax.random.PRNGKey(0))
    p = jax.device_get(sample_k(buf, jax.random.PRNGKey(2), 4000, k))
    d = jax.device_get(buf.data)
    done = d.terminated | d.truncated
    assert done.sum() > 20 and set(np.unique(p.steps)) == set(range(1, k + 1))
    for start, i in zip(p.start, p.steps):
        slots = (start + E * np.arange(i)) % cap
        np.testing.assert_array_equal(d.next_obs[slots[:-1]], d.obs[slots[1:]])
        assert not done[slots[:-1]].any()


# --- config -------------------------------------------------------------------------------

def test_default_weights_keep_the_one_step_scale():
    assert default_multistep_weights((1,)) == (1.0,)
    np.testing.assert_allclose(default_multistep_weights((1, 2, 4)), [1 / 3, 1 / 6, 1 / 12])
    cfg = tiny_tdil(multistep_ks=(1, 2, 4))
    np.testing.assert_allclose(cfg.effective_multistep_weights, [1 / 3, 1 / 6, 1 / 12])


@pytest.mark.parametrize("kw,words", [
    (dict(multistep_ks=(2, 4)), "must start with 1"),
    (dict(multistep_ks=(1, 4, 2)), "strictly increasing"),
    (dict(multistep_ks=(1, 40)), "episode_length"),
    (dict(multistep_ks=(1, 2), buffer_size=64, warmup_steps=64, batch_size=32, num_envs=64,
          chunk_env_steps=64, eval_every=64), "buffer_size"),
    (dict(multistep_weights=(1.0,)), "needs multistep_ks"),
    (dict(multistep_ks=(1, 2), multistep_weights=(1.0,)), "one weight per k"),
    (dict(multistep_ks=(1, 2), multistep_weights=(1.0, -1.0)), ">= 0"),
    (dict(multistep_ks=(1, 2), multistep_weights=(0.0, 0.0)), "at least one"),
    (dict(multistep_ks=(1, 2), multistep_weights=(1.0, float("nan"))), "finite"),
    (dict(multistep_ks=(1, 2), algo="gail"), "--algo tdil"),
])
def test_bad_multistep_settings_are_refused(kw, words):
    with pytest.raises(ConfigError, match=words):
        tiny_tdil(**kw)


def test_set_flags_parse_the_tuples():
    from tdil_jax.config import coerce
    assert coerce("multistep_ks", "1,2,4") == (1, 2, 4)
    assert coerce("multistep_weights", "0.5, 0.25,0.25") == (0.5, 0.25, 0.25)
    with pytest.raises(ConfigError, match="multistep_weights"):
        coerce("multistep_weights", "1,x")


# --- reward ------------------------------------------------------------------------------

def test_head_rewards_share_the_hidden_layers_on_every_path():
    from tdil_jax.agent import rewards
    from tdil_jax.agent.networks import PairDiscriminator

    net = PairDiscriminator((16, 16), num_heads=3)
    x = jax.random.normal(jax.random.PRNGKey(0), (8, 3))
    e = jax.random.normal(jax.random.PRNGKey(1), (5, 3))
    p = net.init(jax.random.PRNGKey(2), x, x)
    w = jnp.asarray([0.5, 0.3, 0.2])
    want = jax.nn.sigmoid(jax.vmap(lambda a: net.apply(p, jnp.broadcast_to(a, e.shape), e))(x)).sum(1)  # [B, 3]
    for path, tol in (("faithful", 1e-6), ("split", 1e-5), ("split_bf16", 2e-2)):
        per_k = rewards.head_rewards(net.apply, p, x, e, path)
        np.testing.assert_allclose(per_k, want, rtol=tol)
        np.testing.assert_allclose(rewards.tdil_reward(net.apply, p, x, e, path, w), want @ w, rtol=tol)


# --- the trainer ------------------------------------------------------------------------------

def test_k_set_of_one_is_bit_identical_to_one_step_tdil(tiny_tdil_trainer, point_demo):
    """multistep_ks = (1,), w = (1,) runs the multi-head code (K = 1 head, the weights read
    from hparams): same seed, 2 chunks, every state leaf, metric and eval number equal."""
    def run(tr):
        s = tr.prefill(tr.init(jax.random.PRNGKey(7)))
        ms = []
        for _ in range(2):
            s, m = tr.train_chunk(s)
            ms.append(jax.device_get(m))
        return jax.device_get(s), ms, jax.device_get(tr.evaluate(s, jax.random.PRNGKey(8)))

    a, ma, ea = run(tiny_tdil_trainer)
    b, mb, eb = run(make_tdil_trainer(tiny_tdil(multistep_ks=(1,), multistep_weights=(1.0,)), point_demo))
    hp = dict(b.hparams)
    np.testing.assert_array_equal(hp.pop("multistep_weights"), [1.0])
    b = b.replace(hparams=hp)
    la, lb = jax.tree_util.tree_flatten_with_path(a)[0], jax.tree_util.tree_leaves(b)
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for (path, x), y in zip(la, lb):
        assert x.dtype == y.dtype and np.array_equal(x, y), jax.tree_util.keystr(path)
    for m, n in zip(ma, mb):
        assert set(m) == set(n) and all(np.array_equal(m[k], n[k], equal_nan=True) for k in m)
    assert all(np.array_equal(ea[k], eb[k]) for k in ea)


@pytest.fixture(scope="module")
def multi(point_demo):
    """ks = {1, 2, 4}: the same start state trained one chunk with weights w and with 2w in
    the same compiled program (chunks of one iteration, 4 updates: both train the same D),
    then a second chunk."""
    cfg = tiny_tdil(multistep_ks=(1, 2, 4), chunk_env_steps=4, eval_every=4)
    tr = make_tdil_trainer(cfg, point_demo)
    w = np.asarray(cfg.effective_multistep_weights, np.float32)
    start = lambda: tr.prefill(tr.init(jax.random.PRNGKey(0)))
    s, m_w = tr.train_chunk(start())
    s2 = start()
    s2, m_2w = tr.train_chunk(s2.replace(hparams={**s2.hparams, "multistep_weights": jnp.asarray(2 * w)}))
    s, m = tr.train_chunk(s)
    return {"cfg": cfg, "tr": tr, "s": s, "ms": [jax.device_get(x) for x in (m_w, m_2w, m)],
            "ev": jax.device_get(tr.evaluate(s, jax.random.PRNGKey(1)))}


def test_weights_are_dynamic_settings(multi):
    m_w, m_2w, _ = multi["ms"]
    np.testing.assert_allclose(m_2w["reward/agent"], 2 * m_w["reward/agent"], rtol=1e-6)
    np.testing.assert_allclose(m_2w["reward/expert"], 2 * m_w["reward/expert"], rtol=1e-6)
    for k in ("td/loss", "td/k2/loss", "td/k4/acc_pos"):
        np.testing.assert_array_equal(m_w[k], m_2w[k])     # the same D in both
    assert multi["tr"].train_chunk._cache_size() == 1      # one program for both weights


def test_weights_sweep_per_run(multi):
    tr, cfg = multi["tr"], multi["cfg"]
    one = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    states = jax.tree_util.tree_map(lambda x: jnp.zeros((3, *x.shape), x.dtype), one)
    values = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), cfg.effective_multistep_weights]
    states = sweep_spec.apply_sweep(states, "multistep_weights", values)
    np.testing.assert_allclose(sweep_spec.swept_values(states, "multistep_weights"), values, rtol=1e-7)
    with pytest.raises(ConfigError, match="one weight per k"):
        sweep_spec.apply_sweep(states, "multistep_weights", [(1.0, 0.0)] * 3)


def test_multistep_is_one_program_with_per_k_logs(multi):
    tr, s = multi["tr"], multi["s"]
    assert tr.train_chunk._cache_size() == 1
    assert callback_primitives(jax.make_jaxpr(tr.train_chunk)(s)) == []
    m = multi["ms"][-1]
    for k in ("td/acc_pos", "td/acc_easy", "td/acc_hard", "td/k2/acc_pos", "td/k2/acc_easy",
              "td/k2/acc_hard", "td/k4/acc_pos", "td/k4/acc_easy", "td/k4/acc_hard", "td/loss_all_k"):
        assert k in m and np.isfinite(m[k]), k
    assert s.extra.disc_params["params"]["MLP_0"]["Dense_2"]["kernel"].shape[-1] == 3   # one head per k
    ev = multi["ev"]
    assert np.all(np.isfinite(ev["score"])) and ev["expert_score"] > 0


def test_tuple_sweep_values_parse_validate_and_print():
    cfg = tiny_tdil(multistep_ks=(1, 2))
    field, values = sweep_spec.parse_sweep("multistep_weights=1/0,0.5/0.5")
    assert field == "multistep_weights" and values == [(1.0, 0.0), (0.5, 0.5)]
    assert sweep_spec.sweep_config(cfg, field, values) == cfg
    with pytest.raises(ConfigError, match="one weight per k"):
        sweep_spec.sweep_config(cfg, field, [(1.0, 0.0, 0.0)])
    with pytest.raises(ConfigError, match="needs multistep_ks"):
        sweep_spec.sweep_config(tiny_tdil(), field, values)
    with pytest.raises(ConfigError, match="a/b"):
        sweep_spec.parse_sweep("multistep_weights=1/x")
    assert results.format_value((1.0, 0.25)) == "1/0.25" and results.format_value(0.5) == "0.5"
    assert sweep_spec.value_columns(field, (1.0, 0.5)) == {"sweep/multistep_weights/0": 1.0,
                                                       "sweep/multistep_weights/1": 0.5}
    runs = [{"run": 0, "value": (1.0, 0.0)}, {"run": 1, "value": (0.5, 0.5)}]
    rows = [{"seed": r, "env_steps": 10, "eval/return": -1.0 - r, "eval/relative_reward": 0.5} for r in (0, 1)]
    text = results.format_table(results.summarize(results.entries_from_rows(rows, runs, -1.0), field), field)
    assert "1/0" in text and "0.5/0.5" in text


def test_cli_refuses_a_weight_sweep_without_ks(point_demo_path, tmp_path, capsys):
    from tdil_jax.train import main

    rc = main(["--env", "point", "--demo", str(point_demo_path), "--out", str(tmp_path / "r"), "--quiet",
               *tiny_cli(), "--seeds", "2", "--sweep", "multistep_weights=1/0,0/1"])
    err = capsys.readouterr().err
    assert rc == 2 and "multistep_ks" in err and len(err.strip().splitlines()) == 1
