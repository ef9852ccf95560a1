"""Seeds and sweeps in one program (tdil_jax.sweep): batched == single runs, seeds differ,
sharded == unsharded (4 simulated host devices, in a subprocess), static sweeps refused,
per-run sweep values, and the --seeds command line."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from tdil_jax import demos, sweep
from tdil_jax.config import ConfigError, make_config
from tdil_jax.tdil import make_tdil_trainer

from conftest import tiny_cli, tiny_tdil

R = 4          # runs in the batched fixture (divisible by the 4 simulated devices)
CHUNKS = 2
EQ = dict(chunk_env_steps=40, eval_every=40)  # 40 updates per chunk (see REL_TOL)
# Tolerance: float leaves within REL_TOL x the leaf's largest |value|; integers, bools, keys
# and counters exactly. vmap turns the matmuls into batched matmuls (and XLA fuses the
# batched / sharded programs differently), so float32 results are not bitwise the single
# run's. Measured on CPU after 2 chunks of 40 updates: <= 4e-6 (batched vs single, sharded
# vs unsharded); init and prefill are exact. Training amplifies such roundings whenever a
# discrete choice flips (min of the twin critics, ReLU kinks, log-std clip): with 200
# updates per chunk one run of four reached 6e-3 in the actor's Adam moments after 2
# chunks, which is why the chunks here are short.
REL_TOL = 5e-5


def _host(tree):
    return jax.tree_util.tree_map(lambda x: np.array(x), jax.device_get(tree))


def assert_close_leaves(a, b, rel=REL_TOL):
    """Leaf by leaf: integers and bools exactly, floats within rel x the leaf's max |value|."""
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype
        if x.size == 0:
            continue
        if not np.issubdtype(x.dtype, np.floating):
            np.testing.assert_array_equal(x, y)
        else:
            scale = float(np.max(np.abs(y.astype(np.float64))))
            err = float(np.max(np.abs(x.astype(np.float64) - y.astype(np.float64))))
            assert err <= rel * scale + 1e-30, (err, scale)


@pytest.fixture(scope="module")
def demo(point_demo_path):
    return demos.load(point_demo_path, 1, obs_size=2, action_size=2)


@pytest.fixture(scope="module")
def sharded_proc(point_demo_path, tmp_path_factory):
    """The 4-device sharded run, started in a subprocess (in parallel with the other tests)."""
    out = tmp_path_factory.mktemp("sharded") / "sharded.npz"
    here = Path(__file__).resolve().parent
    script = _SHARDED_SCRIPT.format(tests=str(here), root=str(here.parent), demo=str(point_demo_path),
                                    R=R, chunks=CHUNKS, eq=EQ, out=str(out))
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS="--xla_force_host_platform_device_count=4 --xla_cpu_multi_thread_eigen=false "
                         "intra_op_parallelism_threads=1")
    log = open(out.with_suffix(".log"), "w")
    p = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=log, stderr=subprocess.STDOUT)
    yield p, out
    if p.poll() is None:
        p.kill()
        p.wait()
    log.close()


@pytest.fixture(scope="module")
def batched(demo, sharded_proc):
    """The compiled batched trainer, its keys, the init states and the states after 2 chunks."""
    tr = make_tdil_trainer(tiny_tdil(**EQ), demo)
    bt = sweep.make_batched(tr, R)
    keys = sweep.run_keys(tr.cfg.seed, R)
    s = bt.init(keys)
    init = _host(s)
    s = bt.prefill(s)
    prefilled = _host(s)
    outputs, metrics = [], []
    for _ in range(CHUNKS):
        s, m = bt.train_chunk(s)
        outputs.append(_host(s))
        metrics.append(jax.device_get(m))
    return {"tr": tr, "bt": bt, "keys": keys, "init": init, "prefilled": prefilled,
            "outputs": outputs, "final": outputs[-1], "metrics": metrics[-1], "all_metrics": metrics,
            "states": s}


def test_keys_from_one_root():
    keys = np.asarray(sweep.run_keys(3, 4))
    np.testing.assert_array_equal(keys, np.asarray(jax.random.split(jax.random.PRNGKey(3), 4)))
    assert len({tuple(k) for k in keys}) == 4


def test_every_leaf_has_the_run_axis(batched):
    for leaf in jax.tree_util.tree_leaves(batched["final"]):
        assert leaf.shape[0] == R
    assert all(np.asarray(v).shape == (R,) for v in batched["metrics"].values())


def test_batched_equals_single_runs(batched):
    tr, keys = batched["tr"], batched["keys"]
    for i in range(R):
        # init and prefill: exactly the single run's
        s = tr.prefill(tr.init(keys[i]))
        assert_close_leaves(sweep.run_slice(batched["prefilled"], i), _host(s), rel=0.0)
    for i in (0, R - 1):   # vmap(train)(keys)[i] vs train(keys[i]), 2 chunks end to end
        s = tr.prefill(tr.init(keys[i]))
        for c in range(CHUNKS):
            s, m = tr.train_chunk(s)
            m = jax.device_get(m)
            for k, v in m.items():
                np.testing.assert_allclose(batched["all_metrics"][c][k][i], v, rtol=1e-4, atol=1e-6,
                                           err_msg=k)
        assert_close_leaves(sweep.run_slice(batched["final"], i), _host(s))


def test_chunk_compiled_once(batched):
    bt, s = batched["bt"], batched["states"]
    s, _ = bt.train_chunk(s)
    batched["states"] = s
    assert bt.train_chunk._cache_size() == 1


def test_seeds_differ(batched):
    init, pre = batched["init"], batched["prefilled"]

    def flat(tree):  # [R, everything]
        return np.concatenate([np.asarray(l).reshape(R, -1) for l in jax.tree_util.tree_leaves(tree)], axis=1)

    actors, critics, discs = (flat(init.sac.actor_params), flat(init.sac.critic_params),
                              flat(init.extra.disc_params))
    reset_obs, obs = flat(init.env_state.inner.obs), flat(pre.env_state.inner.obs)
    for i in range(R):
        for j in range(i + 1, R):
            for x in (actors, critics, discs):                       # network inits
                assert not np.array_equal(x[i], x[j])
            assert not np.array_equal(reset_obs[i], reset_obs[j])   # env resets
            assert not np.array_equal(obs[i], obs[j])
    assert len({tuple(np.asarray(k)) for k in init.key}) == R       # training streams


def test_eval_batched(batched):
    bt, s = batched["bt"], batched["states"]
    ev = jax.device_get(bt.evaluate(s, batched["keys"]))
    assert ev["return"].shape == (R, tiny_tdil().eval_episodes) and np.isfinite(ev["return"]).all()
    with pytest.raises(ValueError, match="one per run"):
        bt.evaluate(s, batched["keys"][:2])


_SHARDED_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r}); sys.path.insert(0, {root!r})
    import jax, numpy as np
    assert jax.device_count() == 4, jax.devices()
    from tdil_jax import demos, sweep
    from tdil_jax.tdil import make_tdil_trainer
    from conftest import tiny_cli, tiny_tdil
    demo = demos.load({demo!r}, 1, obs_size=2, action_size=2)
    tr = make_tdil_trainer(tiny_tdil(**{eq!r}), demo)
    bt = sweep.make_batched(tr, {R})
    s = sweep.shard_runs(bt.init(sweep.run_keys(tr.cfg.seed, {R})))
    s = bt.prefill(s)
    for _ in range({chunks}):
        s, _ = bt.train_chunk(s)
    assert bt.train_chunk._cache_size() == 1
    leaves = jax.tree_util.tree_leaves(s)
    spread = sorted({{len(l.sharding.device_set) for l in leaves}})
    np.savez({out!r}, spread=np.asarray(spread),
             **{{f"l{{i}}": np.asarray(jax.device_get(l)) for i, l in enumerate(leaves)}})
""")


def test_sharded_equals_unsharded(batched, sharded_proc):
    """4 simulated host devices (XLA_FLAGS set before jax is imported, so a subprocess)."""
    p, out = sharded_proc
    p.wait(timeout=300)
    assert p.returncode == 0, out.with_suffix(".log").read_text()[-3000:]
    got = np.load(out)
    assert list(got["spread"]) == [4]  # every leaf stays split over the 4 devices
    leaves = jax.tree_util.tree_leaves(batched["final"])
    assert_close_leaves([got[f"l{i}"] for i in range(len(leaves))], leaves)


def test_shard_runs_needs_divisible_runs(batched):
    devs = [jax.devices()[0]] * 3
    with pytest.raises(ValueError, match="divisible by 3"):
        sweep.shard_runs(batched["init"], devs)


@pytest.mark.parametrize("spec", ["batch_size=32,64", "hidden_sizes=16,32", "hard_negatives=0,1",
                                  "num_demos=1,2"])
def test_static_sweep_refused(spec):
    with pytest.raises(ConfigError) as e:
        sweep.parse_sweep(spec)
    msg = str(e.value)
    field = spec.split("=")[0]
    assert len(msg.splitlines()) == 1 and f"'{field}'" in msg
    assert "compiled program" in msg and "launch/" in msg


def test_unsweepable_and_bad_specs_refused(batched):
    for spec in ("init_alpha=0.5,1", "target_entropy_scale=1,2", "nope=1,2", "beta", "beta=a,b",
                 "seed=1,2"):
        with pytest.raises(ConfigError):
            sweep.parse_sweep(spec)
    with pytest.raises(ConfigError, match="alpha"):
        sweep.sweep_config(tiny_tdil(), "alpha_pos", [0.5, 1.5])  # values are validated
    with pytest.raises(ConfigError, match="gail_lr"):  # GAIL off: no GAIL optimiser to sweep
        sweep.apply_sweep(batched["init"], "gail_lr", [1e-3] * R)
    with pytest.raises(ConfigError, match="gail_lr"):
        sweep.sweep_config(tiny_tdil(), "gail_lr", [1e-3, 1e-4])
    assert sweep.sweep_config(tiny_tdil(variant="tdil+irl"), "gail_lr", [1e-3]).effective_beta == 0.9


def test_parse_sweep():
    assert sweep.parse_sweep("beta=0,0.1,0.5") == ("beta", [0.0, 0.1, 0.5])
    assert sweep.parse_sweep(" actor_lr = 1e-4,3e-4 ") == ("actor_lr", [1e-4, 3e-4])


def test_learning_rate_sweep_sets_optimiser_states(batched):
    s = batched["init"]
    for field, (outer, attr) in sweep.LR_FIELDS.items():
        if field == "gail_lr":
            continue
        vals = [1e-4 * (i + 1) for i in range(R)]
        s2 = sweep.apply_sweep(s, field, vals)
        np.testing.assert_allclose(sweep.swept_values(s2, field), vals, rtol=1e-6)
        assert getattr(getattr(s2, outer), attr).hyperparams["learning_rate"].shape == (R,)
    s2 = sweep.apply_sweep(s, "gamma", [0.9, 0.95, 0.97, 0.99])
    np.testing.assert_allclose(np.asarray(s2.hparams["gamma"]), [0.9, 0.95, 0.97, 0.99], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s2.hparams["tau"]), np.asarray(s.hparams["tau"]))


def test_beta_sweep_turns_gail_on_and_sets_hparams(demo, batched):
    values = [0.0, 0.5]
    cfg = sweep.sweep_config(tiny_tdil(), "beta", values)
    assert cfg.effective_beta == 0.5          # the program is built with GAIL on
    tr = make_tdil_trainer(cfg, demo)
    bt = sweep.make_batched(tr, R)
    abstract = jax.eval_shape(bt.init, sweep.run_keys(cfg.seed, R))  # traced, not compiled
    assert abstract.extra.gail_params is not None
    assert all(l.shape[0] == R for l in jax.tree_util.tree_leaves(abstract.extra.gail_opt_state))
    # per-run values: run i has values[i // seeds] (2 seeds x 2 values)
    per_run = [values[i // 2] for i in range(R)]
    s = sweep.apply_sweep(batched["init"], "beta", per_run)
    np.testing.assert_array_equal(np.asarray(s.hparams["beta"]), np.float32(per_run))
    assert np.asarray(s.hparams["beta"]).dtype == np.float32
    np.testing.assert_array_equal(np.asarray(s.hparams["gamma"]), batched["init"].hparams["gamma"])
    # the original is untouched (apply_sweep is functional)
    np.testing.assert_array_equal(batched["init"].hparams["beta"], np.zeros(R, np.float32))
    # all-zero beta sweep: GAIL stays off
    assert sweep.sweep_config(tiny_tdil(), "beta", [0.0]).effective_beta == 0.0


def test_results_from_rows():
    rows = [{"seed": 0, "env_steps": 1, "eval/return": 10.0, "eval/relative_reward": 0.9},
            {"seed": 0, "env_steps": 2, "eval/return": 30.0, "eval/relative_reward": 0.5},
            {"seed": 0, "env_steps": 3, "eval/return": 20.0, "eval/relative_reward": 0.7},
            {"seed": 1, "env_steps": 1, "eval/return": 40.0, "eval/relative_reward": 0.1},
            {"seed": 1, "env_steps": 2, "eval/return": 50.0, "eval/relative_reward": 0.8}]
    runs = [{"run": 0, "value": 0.1}, {"run": 1, "value": 0.1}]
    (e,) = sweep.summarize(rows, runs, 10.0, "beta")
    assert runs[0]["final_return"] == 20.0 and runs[0]["oracle_return"] == 30.0
    assert runs[0]["blind_return"] == 10.0 and runs[1]["blind_return"] == 50.0
    assert e["final_normalized"]["mean"] == pytest.approx(3.5) and e["final_normalized"]["std"] == pytest.approx(1.5)
    assert e["oracle_normalized"]["mean"] == pytest.approx(4.0)
    assert e["blind_normalized"]["mean"] == pytest.approx(3.0)


def test_cli_seeds(point_demo_path, tmp_path, capsys):
    from tdil_jax.train import main

    out = tmp_path / "sweep"
    rc = main(["--env", "point", "--demo", str(point_demo_path), "--steps", "528", "--out", str(out),
               "--quiet", "--seeds", "2", *tiny_cli()])
    assert rc == 0
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert {r["seed"] for r in rows} == {0, 1}
    for s in (0, 1):
        mine = [r for r in rows if r["seed"] == s]
        assert mine[-1]["env_steps"] >= 528 and "eval/relative_reward" in mine[-1]
        assert any((out / f"run{s}" / "checkpoints").iterdir())
    res = json.loads((out / "results.json").read_text())
    assert res["num_runs"] == 2 and len(res["table"]) == 1
    entry = res["table"][0]
    for k in ("final", "oracle", "blind"):
        assert entry[f"{k}_normalized"]["n"] == 2 and np.isfinite(entry[f"{k}_normalized"]["mean"])
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert "final" in capsys.readouterr().err
    # each run's checkpoint is a single-run TrainState of its own
    from tdil_jax.checkpoint import Checkpointer

    saved = json.loads((out / "config.json").read_text())
    cfg = make_config("point", {k: v for k, v in saved["config"].items() if k != "env"})
    tr = make_tdil_trainer(cfg, demos.load(point_demo_path, cfg.num_demos, obs_size=2, action_size=2))
    like = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    got = []
    for s in (0, 1):
        ck = Checkpointer(out / f"run{s}" / "checkpoints")
        got.append(ck.restore(None, like))
        ck.close()
    assert int(got[0].env_steps) == int(got[1].env_steps) == rows[-1]["env_steps"]
    a0, a1 = (jax.tree_util.tree_leaves(g.sac.actor_params)[-1] for g in got)
    assert a0.shape == jax.tree_util.tree_leaves(like.sac.actor_params)[-1].shape
    assert not np.array_equal(np.asarray(a0), np.asarray(a1))


def test_cli_static_sweep_exits_2(point_demo_path, tmp_path, capsys):
    from tdil_jax.train import main

    rc = main(["--env", "point", "--demo", str(point_demo_path), "--out", str(tmp_path / "r"),
               "--seeds", "2", "--sweep", "batch_size=32,64"])
    err = capsys.readouterr().err
    assert rc == 2 and "batch_size" in err and "launch/" in err and len(err.strip().splitlines()) == 1
