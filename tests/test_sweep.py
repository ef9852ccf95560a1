"""Seeds and sweeps in one program (tdil_jax.run.sweep): batched == single runs, seeds differ,
sharded == unsharded (4 simulated host devices, in a subprocess), static sweeps refused,
per-run sweep values, and the --seeds command line."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from tdil_jax.run import batching, results, sweep, sweep_spec
from tdil_jax import demos
from tdil_jax.config import hparams
from tdil_jax.config import ConfigError, make_config
from tdil_jax.run.runs import run_slice
from tdil_jax.agent.tdil import make_tdil_trainer

from conftest import sigkill_during_a_checkpoint_write, tiny_tdil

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
    bt = batching.make_batched(tr, R)
    keys = batching.run_keys(tr.cfg.seed, R)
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


def test_run_i_has_the_key_of_seed_root_plus_i():
    keys = np.asarray(batching.run_keys(3, 4))
    for i in range(4):  # the key a single run with --seed 3+i starts from (loop.run: PRNGKey(seed))
        np.testing.assert_array_equal(keys[i], np.asarray(jax.random.PRNGKey(3 + i)))
    assert len({tuple(k) for k in keys}) == 4
    # 2 seeds x 3 values: every value sees seeds 3, 4; process 1 of a launch gets seeds 5, 6
    assert batching.run_seeds(3, 2, 3) == [3, 4, 3, 4, 3, 4]
    assert batching.run_seeds(3, 2, 1, process=1) == [5, 6]


def test_every_leaf_has_the_run_axis(batched):
    for leaf in jax.tree_util.tree_leaves(batched["final"]):
        assert leaf.shape[0] == R
    assert all(np.asarray(v).shape == (R,) for v in batched["metrics"].values())


def test_batched_equals_single_runs(batched):
    tr = batched["tr"]
    single = lambda i: tr.prefill(tr.init(jax.random.PRNGKey(tr.cfg.seed + i)))  # as loop.run starts
    for i in range(R):
        # init and prefill: exactly the single run's with seed cfg.seed + i
        assert_close_leaves(run_slice(batched["prefilled"], i), _host(single(i)), rel=0.0)
    for i in (0, R - 1):   # vmap(train)(keys)[i] vs train(keys[i]), 2 chunks end to end
        s = single(i)
        for c in range(CHUNKS):
            s, m = tr.train_chunk(s)
            m = jax.device_get(m)
            for k, v in m.items():
                np.testing.assert_allclose(batched["all_metrics"][c][k][i], v, rtol=1e-4, atol=1e-6,
                                           err_msg=k)
        assert_close_leaves(run_slice(batched["final"], i), _host(s))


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
    from tdil_jax.run import batching, sweep
    from tdil_jax import demos
    from tdil_jax.config import hparams
    from tdil_jax.agent.tdil import make_tdil_trainer
    from conftest import tiny_cli, tiny_tdil
    demo = demos.load({demo!r}, 1, obs_size=2, action_size=2)
    tr = make_tdil_trainer(tiny_tdil(**{eq!r}), demo)
    bt = batching.make_batched(tr, {R})
    s = batching.shard_runs(bt.init(batching.run_keys(tr.cfg.seed, {R})))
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
        batching.shard_runs(batched["init"], devs)


@pytest.mark.parametrize("spec", ["batch_size=32,64", "hidden_sizes=16,32", "hard_negatives=0,1",
                                  "num_demos=1,2"])
def test_static_sweep_refused(spec):
    with pytest.raises(ConfigError) as e:
        sweep_spec.parse_sweep(spec)
    msg = str(e.value)
    field = spec.split("=")[0]
    assert len(msg.splitlines()) == 1 and f"'{field}'" in msg
    assert "compiled program" in msg and "launch/" in msg


def test_unsweepable_and_bad_specs_refused(batched):
    for spec in ("init_alpha=0.5,1", "target_entropy_scale=1,2", "nope=1,2", "beta", "beta=a,b",
                 "seed=1,2"):
        with pytest.raises(ConfigError):
            sweep_spec.parse_sweep(spec)
    with pytest.raises(ConfigError, match="alpha"):
        sweep_spec.sweep_config(tiny_tdil(), "alpha_pos", [0.5, 1.5])  # values are validated
    with pytest.raises(ConfigError, match="gail_lr"):  # GAIL off: no GAIL optimiser to sweep
        sweep_spec.apply_sweep(batched["init"], "gail_lr", [1e-3] * R)
    with pytest.raises(ConfigError, match="gail_lr"):
        sweep_spec.sweep_config(tiny_tdil(), "gail_lr", [1e-3, 1e-4])
    assert sweep_spec.sweep_config(tiny_tdil(variant="tdil+irl"), "gail_lr", [1e-3]).effective_beta == 0.9


def test_parse_sweep():
    assert sweep_spec.parse_sweep("beta=0,0.1,0.5") == ("beta", [0.0, 0.1, 0.5])
    assert sweep_spec.parse_sweep(" actor_lr = 1e-4,3e-4 ") == ("actor_lr", [1e-4, 3e-4])


def test_learning_rate_sweep_sets_optimiser_states(batched):
    s = batched["init"]
    paths = hparams.lr_state_paths(s)   # every optimiser of the state (GAIL's is off: beta = 0; BC shares the actor's)
    assert sorted(paths) == sorted(set(hparams.of_kind("lr")) - {"gail_lr", "bc_lr"})
    for field, path in paths.items():
        vals = [1e-4 * (i + 1) for i in range(R)]
        s2 = sweep_spec.apply_sweep(s, field, vals)
        np.testing.assert_allclose(sweep_spec.swept_values(s2, field), vals, rtol=1e-6)
        assert hparams.get_path(s2, path).hyperparams["learning_rate"].shape == (R,)
    s2 = sweep_spec.apply_sweep(s, "gamma", [0.9, 0.95, 0.97, 0.99])
    np.testing.assert_allclose(np.asarray(s2.hparams["gamma"]), [0.9, 0.95, 0.97, 0.99], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s2.hparams["tau"]), np.asarray(s.hparams["tau"]))


def test_beta_sweep_turns_gail_on_and_sets_hparams(demo, batched):
    values = [0.0, 0.5]
    cfg = sweep_spec.sweep_config(tiny_tdil(), "beta", values)
    assert cfg.effective_beta == 0.5          # the program is built with GAIL on
    tr = make_tdil_trainer(cfg, demo)
    bt = batching.make_batched(tr, R)
    abstract = jax.eval_shape(bt.init, batching.run_keys(cfg.seed, R))  # traced, not compiled
    assert abstract.extra.gail_params is not None
    assert all(l.shape[0] == R for l in jax.tree_util.tree_leaves(abstract.extra.gail_opt_state))
    # per-run values: run i has values[i // seeds] (2 seeds x 2 values)
    per_run = [values[i // 2] for i in range(R)]
    s = sweep_spec.apply_sweep(batched["init"], "beta", per_run)
    np.testing.assert_array_equal(np.asarray(s.hparams["beta"]), np.float32(per_run))
    assert np.asarray(s.hparams["beta"]).dtype == np.float32
    np.testing.assert_array_equal(np.asarray(s.hparams["gamma"]), batched["init"].hparams["gamma"])
    # the original is untouched (apply_sweep is functional)
    np.testing.assert_array_equal(batched["init"].hparams["beta"], np.zeros(R, np.float32))
    # all-zero beta sweep: GAIL stays off
    assert sweep_spec.sweep_config(tiny_tdil(), "beta", [0.0]).effective_beta == 0.0


def test_results_from_rows():
    rows = [{"seed": 0, "env_steps": 1, "eval/return": 10.0, "eval/relative_reward": 0.9},
            {"seed": 0, "env_steps": 2, "eval/return": 30.0, "eval/relative_reward": 0.5},
            {"seed": 0, "env_steps": 3, "eval/return": 20.0, "eval/relative_reward": 0.7},
            {"seed": 1, "env_steps": 1, "eval/return": 40.0, "eval/relative_reward": 0.1},
            {"seed": 1, "env_steps": 2, "eval/return": 50.0, "eval/relative_reward": 0.8}]
    runs = [{"run": 0, "value": 0.1}, {"run": 1, "value": 0.1}]
    runs = results.entries_from_rows(rows, runs, 10.0)
    (e,) = results.summarize(runs, "beta")
    assert runs[0]["final_return"] == 20.0 and runs[0]["oracle_return"] == 30.0
    assert runs[0]["blind_return"] == 10.0 and runs[1]["blind_return"] == 50.0
    assert runs[0]["blind_decrease_ratio"] == pytest.approx(-2 / 3) and runs[1]["blind_decrease_ratio"] == 0.0
    assert e["final_normalized"]["mean"] == pytest.approx(3.5) and e["final_normalized"]["std"] == pytest.approx(1.5)
    assert e["oracle_normalized"]["mean"] == pytest.approx(4.0)
    assert e["blind_normalized"]["mean"] == pytest.approx(3.0)


def test_cli_static_sweep_exits_2(point_demo_path, tmp_path, capsys):
    from tdil_jax.train import main

    rc = main(["--env", "point", "--demo", str(point_demo_path), "--out", str(tmp_path / "r"),
               "--seeds", "2", "--sweep", "batch_size=32,64"])
    err = capsys.readouterr().err
    assert rc == 2 and "batch_size" in err and "launch/" in err and len(err.strip().splitlines()) == 1


# --- the sweep through loop.run: resume, selected models, NaN guard, evaluate ------------

SWEEP_STEPS = 208                   # the warm-up and 2 chunks of 40 steps, evaluated after each
SWEEP = ("alpha_pos", [0.9, 0.99])  # 2 seeds x 2 values: the R = 4 runs of the batched fixture


def _sweep_program(batched, demo_path, **cfg_changes):
    """The fixture's compiled program, for a config that differs only in what the host reads
    (total_env_steps, checkpoint_every, the demo's path: the compiled chunk does not)."""
    cfg = dataclasses.replace(batched["tr"].cfg, total_env_steps=SWEEP_STEPS, demo=str(demo_path),
                              **cfg_changes)
    bt = batched["bt"]
    return cfg, bt._replace(trainer=bt.trainer._replace(cfg=cfg))


@pytest.fixture(scope="module")
def sweep_dirs(batched, demo, point_demo_path, tmp_path_factory):
    """`--seeds 2 --sweep alpha_pos=0.9,0.99` through run_sweep: uninterrupted, and stopped
    after its first chunk (a deadline of 0 s) then resumed in the same directory."""
    cfg, bt = _sweep_program(batched, point_demo_path)
    root = tmp_path_factory.mktemp("sweep_loop")
    go = lambda name, **kw: sweep.run_sweep(cfg, root / name, seeds=2, sweep=SWEEP, quiet=True,
                                            env_and_demo=(batched["tr"].env, demo), batched=bt, **kw)
    straight = go("straight")
    first = go("killed", deadline_s=0.0)
    resumed = go("killed", resume=True)
    assert bt.train_chunk._cache_size() == 1  # swept and restored states reuse the compiled chunk
    return root / "straight", root / "killed", (straight, first, resumed)


def _rows(run_dir):
    return [{k: v for k, v in json.loads(l).items() if k != "time_s"}
            for l in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _raw_checkpoint(d, step=None):
    from tdil_jax.io.checkpoint import Checkpointer

    ck = Checkpointer(d, keep=None)
    step = ck.latest_step() if step is None else step
    got = {k: np.asarray(v) for k, v in ck._mngr.restore(step).items()}
    ck.close()
    return step, got


def test_sweep_killed_and_resumed_equals_the_uninterrupted_sweep(sweep_dirs):
    straight, killed, (res_s, res_first, res_k) = sweep_dirs
    assert res_first["env_steps"] == 168 and res_k["env_steps"] == res_s["env_steps"] == SWEEP_STEPS
    rows = _rows(straight)
    assert len(rows) == 2 * R and {r["seed"] for r in rows} == set(range(R))
    assert all("eval/relative_reward" in r and "sweep/alpha_pos" in r for r in rows)
    assert _rows(killed) == rows                                    # every metrics row, bit for bit
    for i in range(R):                                              # every leaf of every run's state
        s1, a = _raw_checkpoint(straight / f"run{i}" / "checkpoints")
        s2, b = _raw_checkpoint(killed / f"run{i}" / "checkpoints")
        assert s1 == s2 == SWEEP_STEPS and a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"run {i} {k}")
    # the stopped program kept its chunk-1 checkpoint and its selections carried over
    assert [p.name for p in sorted((killed / "run0" / "checkpoints").iterdir()) if p.name.isdigit()] == ["168", "208"]
    for f in ("selection.json",):
        assert (killed / f).read_text() == (straight / f).read_text()
    for kind in ("oracle", "blind", "last"):
        sa, a = _raw_checkpoint(straight / f"best_{kind}")
        sb, b = _raw_checkpoint(killed / f"best_{kind}")
        assert sa == sb and a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), kind
    assert res_k["table"] == res_s["table"]


def test_sigkill_of_a_sweep_during_a_checkpoint_write_then_resume(batched, sweep_dirs, point_demo_path, tmp_path):
    """The `sweep_dirs` program as a command (`--seeds 2 --sweep alpha_pos=0.9,0.99`), killed
    with SIGKILL while run 1 writes the step-208 checkpoint that run 0 already holds: resume
    takes the newest step both runs hold (168) and each run ends bit for bit as in the
    uninterrupted program (resumed here with the fixture's compiled program, so the one
    process this test starts is the one it kills)."""
    import signal

    from tdil_jax.io.checkpoint import Checkpointer

    cfg, bt = _sweep_program(batched, point_demo_path, checkpoint_every=40)  # a checkpoint per chunk
    base = make_config("point").to_dict()
    sets = [a for k, v in cfg.to_dict().items() if v != base[k] and k not in ("demo", "total_env_steps")
            for a in ("--set", f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}")]
    killed = tmp_path / "killed"
    rc, seen, err = sigkill_during_a_checkpoint_write(
        ["-m", "tdil_jax.train", "--env", "point", "--quiet", *sets, "--steps", str(SWEEP_STEPS),
         "--demo", str(point_demo_path), "--seeds", "2", "--sweep", "alpha_pos=0.9,0.99", "--out", str(killed)],
        killed / "run1" / "checkpoints", {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert rc == -signal.SIGKILL and seen and any("tmp" in n for n in seen), (seen, err[-2000:])
    assert json.loads((killed / "config.json").read_text())["config"] == cfg.to_dict()  # the fixture's program
    held = [Checkpointer(killed / f"run{i}" / "checkpoints", keep=None).all_steps() for i in range(R)]
    assert held[0] == [168, 208] and held[1] == [168], held   # run 0 had written 208, run 1 had not
    res = sweep.run_sweep(cfg, killed, seeds=2, sweep=SWEEP, quiet=True, resume=True, batched=bt,
                          env_and_demo=(batched["tr"].env, demos.load(point_demo_path, 1)))
    straight = sweep_dirs[0]
    assert res["env_steps"] == SWEEP_STEPS
    for i in range(R):
        s1, a = _raw_checkpoint(straight / f"run{i}" / "checkpoints")
        s2, b = _raw_checkpoint(killed / f"run{i}" / "checkpoints")
        assert s1 == s2 == SWEEP_STEPS and a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"run {i} {k}")


def test_sweep_selects_each_runs_own_models(sweep_dirs, demo):
    """Each run's best-blind model is its own policy of the step its relative reward peaked."""

    straight, _, _ = sweep_dirs
    sel = json.loads((straight / "selection.json").read_text())
    rows = [r for r in _rows(straight)]
    assert len(sel) == R
    for i in range(R):
        mine = [r for r in rows if r["seed"] == i]
        assert sel[i]["blind"]["env_steps"] == max(mine, key=lambda r: r["eval/relative_reward"])["env_steps"]
        assert sel[i]["oracle"]["env_steps"] == max(mine, key=lambda r: r["eval/return"])["env_steps"]
    _, blind = _raw_checkpoint(straight / "best_blind")
    steps = blind.pop("leaf%05d" % (len(blind) - 1))      # env_steps: the last leaf
    assert list(steps) == [sel[i]["blind"]["env_steps"] for i in range(R)]
    pol = {s: _raw_checkpoint(straight / "policies", s)[1] for s in set(steps.tolist())}
    for i in range(R):                                      # actor leaves come first, as in policies/
        for k, v in pol[int(steps[i])].items():
            np.testing.assert_array_equal(blind[k][i], v[i])


def test_sweep_best_blind_checkpoint_loads_in_evaluate(sweep_dirs, capsys, tmp_path):
    from tdil_jax import evaluate

    _, killed, _ = sweep_dirs
    sel = json.loads((killed / "selection.json").read_text())
    out = tmp_path / "ev.json"
    assert evaluate.main([str(killed), "--run", "3", "--which", "blind", "--episodes", "2",
                          "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["run"] == 3 and r["env_steps"] == sel[3]["blind"]["env_steps"] and len(r["returns"]) == 2
    assert 0 < r["relative_reward"] and "relative reward" in capsys.readouterr().out
    for argv in ([str(killed)], [str(killed), "--run", "7"]):   # a sweep needs a valid --run
        assert evaluate.main(argv) == 2
        assert "--run I" in capsys.readouterr().err


def test_sweep_resume_from_the_command_line(sweep_dirs, point_demo_path, capsys):
    """`train --resume SWEEP_DIR` finds the seeds and sweep in config.json (finished: nothing
    left to train, the results are written again, the same)."""
    from tdil_jax.train import main

    _, killed, (_, _, res_k) = sweep_dirs
    from tdil_jax.run.rundir import RunDir

    assert RunDir(killed).program() == (2, SWEEP)
    assert main(["--resume", str(killed), "--quiet"]) == 0
    assert json.loads((killed / "report.json").read_text())["table"] == res_k["table"]
    assert "4 runs (2 seeds x alpha_pos=0.9,0.99)" in capsys.readouterr().err


def test_sweep_carried_without_buffers_resumes(batched, demo, sweep_dirs, point_demo_path, tmp_path):
    """bench/carry_run.py on a TDIL sweep: each run's state at its newest step without the
    buffer (networks, discriminators, optimisers, swept values unchanged), and `--resume` of the
    copy refills the buffers and trains every run on to a longer total."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from carry_run import main as carry_run

    _, killed, _ = sweep_dirs
    carried = tmp_path / "carried"
    assert carry_run([str(killed), str(carried)]) == 0
    assert json.loads((carried / "config.json").read_text())["config"]["checkpoint_buffer"] is False
    for i in range(R):
        s1, full = _raw_checkpoint(killed / f"run{i}" / "checkpoints")
        s2, light = _raw_checkpoint(carried / f"run{i}" / "checkpoints")
        assert s1 == s2 == SWEEP_STEPS and len(light) < len(full)
        kept = [v for v in full.values() if v.size < 1000]   # the buffer's arrays are the large leaves
        assert sum(any(np.array_equal(v, w) for w in light.values() if w.shape == v.shape) for v in kept) == len(kept)
    cfg, bt = _sweep_program(batched, point_demo_path, checkpoint_buffer=False)
    cfg = dataclasses.replace(cfg, total_env_steps=SWEEP_STEPS + 80)
    bt = bt._replace(trainer=bt.trainer._replace(cfg=cfg))
    res = sweep.run_sweep(cfg, carried, seeds=2, sweep=SWEEP, quiet=True, resume=True, batched=bt,
                          env_and_demo=(batched["tr"].env, demo))
    assert res["env_steps"] == SWEEP_STEPS + 80
    rows = _rows(carried)
    assert sorted({r["env_steps"] for r in rows}) == [168, 208, 248, 288] and {r["seed"] for r in rows} == set(range(R))
    new = [r for r in rows if r["env_steps"] > SWEEP_STEPS]
    assert len(new) == 2 * R and np.isfinite([r["critic_loss"] for r in new]).all()
    assert sorted({r["sweep/alpha_pos"] for r in new}) == [0.9, 0.99]


def test_sweep_nan_guard_keeps_the_last_good_checkpoints(batched, demo, point_demo_path, tmp_path):
    """Run 2 comes back from the second chunk with a NaN critic loss: the program stops
    before checkpointing it, naming the run; every run's chunk-1 checkpoint is intact."""
    import jax.numpy as jnp


    cfg, bt = _sweep_program(batched, point_demo_path, checkpoint_every=40)
    calls = []

    def chunk(states):
        states, m = bt.train_chunk(states)
        calls.append(1)
        if len(calls) == 2:
            m = {**m, "critic_loss": m["critic_loss"].at[2].set(jnp.nan)}
        return states, m

    with pytest.raises(FloatingPointError) as e:
        sweep.run_sweep(cfg, tmp_path / "s", seeds=2, sweep=SWEEP, quiet=True,
                        env_and_demo=(batched["tr"].env, demo), batched=bt._replace(train_chunk=chunk))
    msg = str(e.value)
    assert "critic_loss in run 2" in msg and "chunk 1 (env step 208)" in msg and "(env step 168)" in msg, msg
    for i in range(R):
        assert [p.name for p in (tmp_path / "s" / f"run{i}" / "checkpoints").iterdir() if p.name.isdigit()] == ["168"]
    rows = _rows(tmp_path / "s")
    assert len(rows) == 2 * R and np.isnan(rows[-2]["critic_loss"])  # the NaN chunk's rows are logged
