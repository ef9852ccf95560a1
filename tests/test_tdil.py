"""The TDIL train_step as one program: no callbacks, traced once, deterministic; variants; CLI."""

import json

import jax
import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.agent.tdil import make_tdil_trainer

from conftest import tiny_cli, tiny_tdil


def callback_primitives(jaxpr) -> list[str]:
    """Names of callback-like primitives anywhere in a (closed) jaxpr, sub-jaxprs included."""
    found = []
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    for eqn in jaxpr.eqns:
        if "callback" in eqn.primitive.name or eqn.primitive.name in ("debug_print", "io_callback"):
            found.append(eqn.primitive.name)
        for v in eqn.params.values():
            for sub in (v if isinstance(v, (list, tuple)) else [v]):
                if hasattr(sub, "eqns") or hasattr(sub, "jaxpr"):
                    found += callback_primitives(sub)
    return found


@pytest.fixture(scope="module")
def demo(point_demo_path):
    return demos.load(point_demo_path, 1, obs_size=2, action_size=2)


@pytest.fixture(scope="module")
def bc_run(tiny_tdil_trainer):
    tr = tiny_tdil_trainer
    s = tr.prefill(tr.init(jax.random.PRNGKey(0)))
    s, m = tr.train_chunk(s)
    return tr, s, jax.device_get(m)


def test_walker_detects_a_callback():
    def f(x):
        jax.debug.print("x={x}", x=x)
        return jax.lax.scan(lambda c, _: (c + 1, None), x, None, length=2)[0]
    assert callback_primitives(jax.make_jaxpr(f)(1.0))


def test_chunk_has_no_host_callbacks(bc_run):
    tr, s, _ = bc_run
    jaxpr = jax.make_jaxpr(tr.train_chunk)(s)
    assert callback_primitives(jaxpr) == []
    names = str(jaxpr)
    assert "scan" in names  # the chunk is a scan of train_step


def test_chunk_traced_once_across_chunks(bc_run):
    tr, s, _ = bc_run
    for _ in range(2):
        s, _ = tr.train_chunk(s)
    assert tr.train_chunk._cache_size() == 1


def test_metrics_present_and_finite(bc_run):
    _, s, m = bc_run
    for k in ("td/loss", "td/acc_pos", "td/acc_easy", "td/acc_hard", "bc_mse", "expert_critic_loss",
              "reward/agent", "reward/expert", "actor_filter_kept", "critic_loss", "actor_loss"):
        assert k in m and np.isfinite(m[k]), k
    assert "gail/loss" not in m  # beta = 0: no GAIL step
    # rewards are raw sums of probabilities over the demo's next states
    assert 0.0 <= m["reward/agent"] <= s.extra.expert.next_obs.shape[0]


def test_target_discriminator_moves_at_its_rate(demo):
    cfg = tiny_tdil(updates_per_env_step=0.25, chunk_env_steps=4, eval_every=4)  # 1 update per chunk
    tr = make_tdil_trainer(cfg, demo)
    s0 = tr.prefill(tr.init(jax.random.PRNGKey(3)))
    before = jax.device_get(s0.extra)
    s1, _ = tr.train_chunk(s0)
    after = jax.device_get(s1.extra)
    want = jax.tree_util.tree_map(lambda d, t: 1e-4 * d + (1 - 1e-4) * t, after.disc_params,
                                  before.disc_target_params)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8),
                           after.disc_target_params, want)


def test_determinism(bc_run, demo):
    tr, _, _ = bc_run
    a, _ = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(5))))
    b, _ = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(5))))
    eq = jax.tree_util.tree_map(lambda x, y: bool(np.array_equal(x, y)), a, b)
    assert all(jax.tree_util.tree_leaves(eq))


def test_irl_variant_runs_gail_without_bc(demo):
    tr = make_tdil_trainer(tiny_tdil(variant="tdil+irl", hard_negatives=False), demo)
    s, m = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(0))))
    m = jax.device_get(m)
    assert "gail/loss" in m and "bc_mse" not in m
    assert np.isfinite(m["td/acc_hard"])  # scored, not trained on, without hard negatives
    assert float(s.hparams["beta"]) == pytest.approx(0.9)


def test_cli_smoke(point_demo_path, tmp_path):
    from tdil_jax.train import main

    out = tmp_path / "run"
    rc = main(["--env", "point", "--demo", str(point_demo_path), "--steps", "600", "--out", str(out),
               "--quiet", *tiny_cli(), "--num-demos", "2"])
    assert rc == 0
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] >= 600 and "eval/relative_reward" in rows[-1]
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert (out / "metrics.csv").exists() and any((out / "tb").iterdir())
    assert len(list((out / "policies").iterdir())) >= 2
    s = json.loads((out / "report.json").read_text())
    (r,) = s["runs"]
    assert r["oracle_return"] >= r["final_return"] and s["demo_return"] < 0
    saved = json.loads((out / "config.json").read_text())["config"]   # the name and the full config
    assert s["preset"] == saved["preset"] == "default" and s["config"] == saved and saved["num_demos"] == 2


def test_cli_missing_demo_says_how_to_make_one(tmp_path, capsys):
    from tdil_jax.train import main

    rc = main(["--env", "point", "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "tdil_jax.expert" in err and len(err.strip().splitlines()) == 1


def test_cli_bad_value_exits_2(tmp_path, capsys):
    from tdil_jax.train import main

    assert main(["--env", "point", "--alpha", "1.5", "--out", str(tmp_path / "r")]) == 2
    assert "alpha" in capsys.readouterr().err
