"""Issue #9: BC, off-policy GAIL and PWIL on the shared trainer: their rewards / losses on
small cases with known answers, and a CPU smoke run of each through the CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.baselines import pwil
from tdil_jax.baselines.gail import gail_reward

from conftest import tiny_cli, tiny_tdil


# ------------------------------------------------------------------ PWIL reward

def pwil_reference(expert, agent_episode, T, scale=5.0, sharpness=5.0):
    """PWIL's Algorithm 1 written as the paper states it: a Python loop, one atom at a time."""
    D = len(expert)
    w_e = np.full(D, 1.0 / D)
    rewards = []
    for x in agent_episode:
        w_pi, cost = 1.0 / T, 0.0
        d = np.linalg.norm(expert - x, axis=1)
        while w_pi > 1e-12 and (w_e > 1e-12).any():
            j = int(np.argmin(np.where(w_e > 1e-12, d, np.inf)))
            if w_e[j] >= w_pi:
                cost += w_pi * d[j]
                w_e[j] -= w_pi
                w_pi = 0.0
            else:
                cost += w_e[j] * d[j]
                w_pi -= w_e[j]
                w_e[j] = 0.0
        rewards.append(scale * np.exp(-sharpness * T * cost / np.sqrt(expert.shape[1])))
    return np.array(rewards)


@pytest.mark.parametrize("D,T", [(7, 7), (5, 9), (12, 4)])
def test_pwil_greedy_coupling_equals_the_papers_loop(D, T):
    rng = np.random.default_rng(D * 100 + T)
    expert = rng.normal(size=(D, 3)).astype(np.float32)
    episode = rng.normal(size=(T, 3)).astype(np.float32)
    state = pwil.PWILState(atoms=jnp.asarray(expert), mean=jnp.zeros(3), scale=jnp.ones(3),
                           remaining=jnp.full((1, D), 1.0 / D))
    got = []
    for x in episode:
        r, rem = pwil.pwil_reward(state, jnp.asarray(x[None, :2]), jnp.asarray(x[None, 2:]), T, 5.0, 5.0)
        state = state.replace(remaining=rem)
        got.append(float(r[0]))
    np.testing.assert_allclose(got, pwil_reference(expert, episode, T), rtol=1e-4, atol=1e-6)
    assert float(jnp.sum(state.remaining)) == pytest.approx(0.0, abs=1e-5)  # T steps of 1/T moved it all


def test_pwil_replaying_the_demo_earns_the_maximum_reward():
    """An agent that visits the demo's own (s, a) pairs, one per step, moves no mass: c = 0."""
    rng = np.random.default_rng(0)
    atoms = jnp.asarray(rng.normal(size=(6, 4)), jnp.float32)
    state = pwil.PWILState(atoms=atoms, mean=jnp.zeros(4), scale=jnp.ones(4),
                           remaining=jnp.full((1, 6), 1 / 6))
    for t in rng.permutation(6):
        r, rem = pwil.pwil_reward(state, atoms[t:t + 1, :3], atoms[t:t + 1, 3:], 6, 5.0, 5.0)
        state = state.replace(remaining=rem)
        assert float(r[0]) == pytest.approx(5.0, rel=1e-5)
    np.testing.assert_allclose(state.remaining, 0.0, atol=1e-6)


def test_pwil_standardiser():
    x = np.array([[0.0, 1.0, 5.0], [2.0, 1.0, 7.0]], np.float32)
    mean, inv = pwil.standardiser(jnp.asarray(x[:, :2]), jnp.asarray(x[:, 2:]))
    np.testing.assert_allclose(mean, [1.0, 1.0, 6.0])
    np.testing.assert_allclose(inv, [1.0, 1.0, 1.0])  # std 1, 0 (kept at 1), 1


# ------------------------------------------------------------------ GAIL reward

def test_gail_reward_is_minus_log_one_minus_d():
    logit = jnp.asarray([-30.0, -2.0, 0.0, 3.0, 40.0])
    d = jax.nn.sigmoid(logit)
    np.testing.assert_allclose(gail_reward(logit)[1:4], -jnp.log1p(-d[1:4]), rtol=1e-6)
    assert float(gail_reward(logit)[0]) == pytest.approx(np.exp(-30.0), rel=1e-3)  # no underflow to 0
    assert float(gail_reward(logit)[-1]) == pytest.approx(40.0, rel=1e-6)           # no inf


# ------------------------------------------------------------------ the trainers

@pytest.fixture(scope="module")
def trained(point_demo_path):
    """One chunk after the warm-up of each baseline on the point env (tiny sizes)."""
    from tdil_jax.config.algorithms import make_trainer

    out = {}
    demo = demos.load(point_demo_path, 1)
    for algo in ("bc", "gail", "pwil"):
        cfg = tiny_tdil(algo=algo, chunk_env_steps=400, eval_every=400)
        tr = make_trainer(cfg, demo)
        s0 = tr.prefill(tr.init(jax.random.PRNGKey(0)))
        s0 = jax.tree_util.tree_map(lambda x: x.copy() if hasattr(x, "copy") else x, s0)
        before = jax.device_get(s0)
        s1, m = tr.train_chunk(s0)
        out[algo] = (cfg, tr, before, jax.device_get(s1), jax.device_get(m))
    return out


def test_bc_trains_the_actor_only(trained):
    cfg, _, before, after, m = trained["bc"]
    assert "bc_mse" in m and np.isfinite(m["bc_mse"])
    for a, b in zip(jax.tree_util.tree_leaves(before.sac.critic_params),
                    jax.tree_util.tree_leaves(after.sac.critic_params)):
        np.testing.assert_array_equal(a, b)
    changed = any(not np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(before.sac.actor_params),
                                                           jax.tree_util.tree_leaves(after.sac.actor_params)))
    assert changed and int(after.grad_steps) == int(before.grad_steps) + cfg.chunk_env_steps


def test_gail_discriminator_learns_and_rewards_are_relabelled(trained):
    _, _, before, after, m = trained["gail"]
    assert m["gail/acc"] > 0.6, m  # expert vs random-policy pairs are easy to tell apart
    assert m["reward/agent"] > 0 and "critic_loss" in m


def test_pwil_buffer_holds_pwil_rewards_and_couplings_reset_per_episode(trained):
    cfg, _, _, after, _ = trained["pwil"]
    n = int(after.buffer.size)
    r = np.asarray(after.buffer.data.reward[:n])
    assert np.all((r > 0) & (r <= cfg.pwil_scale + 1e-5)), (r.min(), r.max())
    # the remaining atom weight of each env is 1 - (steps into its episode) / T
    t = np.asarray(after.env_state.t)
    np.testing.assert_allclose(np.asarray(after.extra.remaining).sum(-1),
                               np.maximum(0.0, 1.0 - t / cfg.episode_length), atol=1e-4)


@pytest.mark.parametrize("algo", ["bc", "gail", "pwil"])
def test_cli_smoke(algo, tmp_path, point_demo_path, capsys):
    from tdil_jax.train import main

    out = tmp_path / algo
    rc = main(["--env", "point", "--algo", algo, "--quiet", "--demo", str(point_demo_path),
               "--out", str(out), "--steps", "528", *tiny_cli()])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "report.json").read_text())
    (r,) = summary["runs"]
    assert summary["algo"] == algo and summary["variant"] == algo and r["blind_return"] is None
    assert np.isfinite(r["final_return"]) and (out / "best_oracle").is_dir()
    assert json.loads((out / "config.json").read_text())["algo"] == algo


def test_variant_with_a_baseline_is_refused(capsys, tmp_path):
    from tdil_jax.train import main

    assert main(["--env", "point", "--algo", "gail", "--variant", "tdil+irl", "--quiet",
                 "--out", str(tmp_path / "x")]) == 2
    assert "TDIL variant" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
