"""Multi-step expert proximity (docs/MULTISTEP.md): episode-aware k-step pairs from the
replay buffer, the config, bit-exactness of k = {1} against one-step TDIL, and the
multi-head trainer as one traced-once program with per-run weights."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax import buffer, demos, sweep
from tdil_jax.config import ConfigError, default_multistep_weights
from tdil_jax.envs import BatchedEnv, make_env
from tdil_jax.rollout import make_env_step
from tdil_jax.tdil import make_tdil_trainer
from tdil_jax.types import Transition

from conftest import tiny_cli, tiny_tdil
from test_tdil import callback_primitives

sample_k = jax.jit(buffer.sample_k_step, static_argnums=(2, 3, 4))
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
    buf = buffer.init(capacity, 4, 1)
    for b in synthetic_stream(E, iterations):
        buf = insert(buf, b)
    p = jax.device_get(sample_k(buf, jax.random.PRNGKey(1), 20000, k, E))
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
    one = jax.device_get(sample_k(buf, jax.random.PRNGKey(1), 20000, 1, E))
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
        (_, b), _ = jax.lax.scan(body, (benv.reset(key), buffer.init(cap, 2, 2)), jax.random.split(key, 60))
        return b

    buf = fill(jax.random.PRNGKey(0))
    p = jax.device_get(sample_k(buf, jax.random.PRNGKey(2), 4000, k, E))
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
