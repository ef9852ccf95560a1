"""Issue #11: every bad input is refused at start-up with one line on stderr and exit code 2,
before any compile and before anything is written; the NaN guard; fuzzing of config and demos."""

import json

import numpy as np
import pytest

from tdil_jax.train import main

from conftest import tiny_cli

POINT = ["--env", "point", "--quiet"]


def refused(capsys, argv, *words, out=None, cli_main=main):
    """Runs the CLI (train by default), checks rc 2, one stderr line (no banner) naming `words`,
    no --out dir."""
    rc = cli_main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err and "tdil:" not in err
    for w in words:
        assert w.lower() in lines[0].lower(), (w, lines[0])
    if out is not None:
        assert not out.exists(), f"{out} was created for a refused run"
    return lines[0]


@pytest.fixture
def out(tmp_path):
    return tmp_path / "run"


# ------------------------------------------------------------------ config and flags

@pytest.mark.parametrize("argv,words", [
    (["--env", "hoper"], ["hoper", "known"]),
    (["--env", "point", "--variant", "tdil+gail"], ["variant", "known"]),
    (["--env", "point", "--algo", "dagger"], ["algo", "known"]),
    (["--env", "point", "--steps", "0"], ["total_env_steps", "positive"]),
    (["--env", "point", "--steps", "-5"], ["total_env_steps", "positive"]),
    (["--env", "point", "--set", "batch_size=0"], ["batch_size", "positive"]),
    (["--env", "point", "--num-envs", "0"], ["num_envs", "positive"]),
    (["--env", "point", "--set", "buffer_size=0"], ["buffer_size", "positive"]),
    (["--env", "point", "--alpha", "0"], ["alpha", "(0, 1)"]),
    (["--env", "point", "--alpha", "1.5"], ["alpha", "(0, 1)"]),
    (["--env", "point", "--beta", "-0.1"], ["beta", "[0, 1]"]),
    (["--env", "point", "--beta", "1.5"], ["beta", "[0, 1]"]),
    (["--env", "point", "--set", "nonsense=1"], ["unknown config field", "nonsense"]),
    (["--env", "point", "--set", "batch_size=big"], ["batch_size", "not a valid int"]),
    (["--env", "point", "--config", "referense"], ["unknown config name", "referense", "reference"]),
])
def test_bad_flags_refused(capsys, out, argv, words):
    refused(capsys, [*argv, "--quiet", "--out", str(out)], *words, out=out)


def test_yaml_unknown_key(capsys, out, tmp_path):
    y = tmp_path / "c.yaml"
    y.write_text("batch_sise: 32\n")
    refused(capsys, [*POINT, "--config", str(y), "--out", str(out)], "unknown config field", "batch_sise",
            out=out)


def test_yaml_wrong_type(capsys, out, tmp_path):
    y = tmp_path / "c.yaml"
    y.write_text("batch_size: [1, 2]\n")
    refused(capsys, [*POINT, "--config", str(y), "--out", str(out)], "batch_size", "not a valid int", out=out)


def test_yaml_missing_file(capsys, out, tmp_path):
    refused(capsys, [*POINT, "--config", str(tmp_path / "nope.yaml"), "--out", str(out)], "does not exist",
            out=out)


# ------------------------------------------------------------------ demos

def test_demo_missing(capsys, out, tmp_path):
    refused(capsys, [*POINT, "--demo", str(tmp_path / "nope.npz"), "--out", str(out)], "does not exist",
            out=out)


def test_demo_pickled(capsys, out, tmp_path):
    f = tmp_path / "evil.npy"
    np.save(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    p = tmp_path / "evil.npz"
    f.rename(p)
    refused(capsys, [*POINT, "--demo", str(p), "--out", str(out)], "pickled", out=out)


def test_demo_wrong_obs_size_before_compile(capsys, out, point_demo_path):
    # hopper: the point demo has obs size 2, hopper 11; refused before anything compiles
    refused(capsys, ["--env", "hopper", "--quiet", "--demo", str(point_demo_path), "--out", str(out)],
            "obs_size is 2 in the demo but env 'hopper' has obs_size 11", "--env hopper", out=out)


def _copy_demo(src, dst, edit):
    with np.load(src) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    edit(arrays)
    np.savez(dst, **arrays)
    return dst


def test_demo_with_nan(capsys, out, tmp_path, point_demo_path):
    def edit(a):
        a["obs"] = a["obs"].astype(np.float32)
        a["obs"][0, 0] = np.nan
    p = _copy_demo(point_demo_path, tmp_path / "nan.npz", edit)
    refused(capsys, [*POINT, "--demo", str(p), "--out", str(out)], "'obs'", "non-finite", "--env point",
            out=out)


def test_demo_truncated(capsys, out, tmp_path, point_demo_path):
    data = point_demo_path.read_bytes()
    p = tmp_path / "trunc.npz"
    p.write_bytes(data[: len(data) // 2])
    refused(capsys, [*POINT, "--demo", str(p), "--out", str(out)], "corrupt or truncated", out=out)


# ------------------------------------------------------------------ resume and --out

def test_resume_expert_dir(capsys, tmp_path):
    run = tmp_path / "expert"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "sac-expert", "config": {"env": "point"}}))
    before = sorted(p.name for p in run.rglob("*"))
    refused(capsys, ["--resume", str(run), "--quiet"], "sac-expert", "not by this command")
    assert sorted(p.name for p in run.rglob("*")) == before


def test_resume_garbage_config(capsys, tmp_path):
    run = tmp_path / "garbage"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text("{not json")
    before = sorted(p.name for p in run.rglob("*"))
    refused(capsys, ["--resume", str(run), "--quiet"], "config.json", "unreadable")
    assert sorted(p.name for p in run.rglob("*")) == before


def test_resume_config_that_no_longer_validates(capsys, tmp_path):
    run = tmp_path / "old"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "tdil+bc", "config": {"env": "point", "batch_size": 0}}))
    before = sorted(p.name for p in run.rglob("*"))
    refused(capsys, ["--resume", str(run), "--quiet"], "no longer validates", "batch_size")
    assert sorted(p.name for p in run.rglob("*")) == before


def test_resume_not_a_run(capsys, tmp_path):
    refused(capsys, ["--resume", str(tmp_path / "nothing"), "--quiet"], "not a run directory")
    assert not (tmp_path / "nothing").exists()


def test_out_not_writable(capsys, tmp_path, point_demo_path):
    f = tmp_path / "file"
    f.write_text("x")
    out = f / "run"
    refused(capsys, [*POINT, "--demo", str(point_demo_path), "--out", str(out)], "cannot be written", "--out")


def test_bad_value_after_good_demo_writes_nothing(capsys, out, point_demo_path):
    # the demo is fine, the config is not: still nothing under --out
    refused(capsys, [*POINT, "--demo", str(point_demo_path), "--set", "gamma=1.5", "--out", str(out)],
            "gamma", out=out)


def test_sweep_refusals_write_nothing(capsys, out, point_demo_path):
    refused(capsys, [*POINT, "--demo", str(point_demo_path), "--seeds", "0", "--out", str(out)], "--seeds",
            out=out)


@pytest.mark.parametrize("algo,field", [("bc", "bc_weight"), ("bc", "gamma"), ("pwil", "beta"),
                                        ("gail", "pwil_scale"), ("tdil", "pwil_sharpness")])
def test_sweep_of_a_setting_the_algorithm_does_not_use_is_refused(capsys, out, point_demo_path, algo, field):
    refused(capsys, [*POINT, "--algo", algo, "--demo", str(point_demo_path), "--seeds", "2",
                     "--sweep", f"{field}=0.5,1", "--out", str(out)], field, f"--algo {algo}", out=out)


# ------------------------------------------------------------------ NaN guard

TINY = ["--env", "point", "--quiet", *tiny_cli(checkpoint_every=200)]


def _poison_second_chunk(monkeypatch, what):
    """Makes the trainer's 2nd chunk come back with a NaN metric or NaN critic parameters.

    Huge learning rates do not do it reliably: 1e10..1e30 blow up in chunk 0 (before any
    checkpoint), 1..1e3 stay finite under Adam's normalisation; so the chunk is poisoned."""
    import jax
    import jax.numpy as jnp

    from tdil_jax.config import algorithms

    real = algorithms.make_trainer

    def make(cfg, demo, env=None):
        tr = real(cfg, demo, env)
        calls = []

        def chunk(state):
            state, m = tr.train_chunk(state)
            calls.append(1)
            if len(calls) == 2:
                if what == "metric":
                    m = {**m, "critic_loss": jnp.nan}
                else:
                    sac = state.sac.replace(critic_params=jax.tree_util.tree_map(
                        lambda x: x * jnp.nan, state.sac.critic_params))
                    state = state.replace(sac=sac)
            return state, m
        return tr._replace(train_chunk=chunk)

    monkeypatch.setattr(algorithms, "make_trainer", make)


@pytest.mark.parametrize("what,quantity", [("metric", "critic_loss"), ("params", "SAC parameters")])
def test_nan_guard_keeps_last_good_checkpoint(capsys, monkeypatch, tmp_path, point_demo_path, what, quantity):
    import jax

    from tdil_jax.run import loop
    from tdil_jax.io.checkpoint import Checkpointer
    from tdil_jax.run.runs import one_run
    from tdil_jax.envs import make_env
    from tdil_jax.agent.tdil import make_tdil_trainer

    _poison_second_chunk(monkeypatch, what)
    out = tmp_path / "run"
    rc = main([*TINY, "--demo", str(point_demo_path), "--steps", "728", "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, lines
    msg = lines[-1]
    assert msg.startswith("error: non-finite") and quantity in msg and "chunk 1" in msg, msg
    assert "env step 528" in msg and "last good checkpoint (env step 328)" in msg, msg
    ck = Checkpointer(out / "checkpoints", keep=None)
    assert ck.latest_step() == 328  # the NaN chunk was not checkpointed
    monkeypatch.undo()
    from tdil_jax.run.rundir import RunDir
    cfg = RunDir(out).config()
    from tdil_jax import demos
    tr = make_tdil_trainer(cfg, demos.load(point_demo_path, cfg.num_demos, obs_size=2, action_size=2),
                           make_env("point"))
    state = one_run(tr).restore([ck])
    assert int(state.env_steps) == 328
    assert bool(loop.params_finite(state.sac))
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(state.sac.critic_params))
    ck.close()


def test_time_limit_ends_within_the_limit(monkeypatch, tmp_path, point_demo_path):
    """--time-limit is a wall-clock budget: the run stops at the last chunk boundary from which
    one more chunk (timed as the longest after the compiling first) would end past it. Each chunk
    is made to take 100 s of a fake clock; with 250 s, chunks 0 and 1 (200 s) run and chunk 2,
    which would end at 300 s, does not (a rule that only checks after a chunk would run it)."""
    import time as real_time

    from tdil_jax.config import algorithms
    from tdil_jax.io.checkpoint import Checkpointer
    from tdil_jax.run import deadline, loop

    clock = {"offset": 0.0}
    fake = type("FakeTime", (), {"time": staticmethod(lambda: real_time.time() + clock["offset"])})
    monkeypatch.setattr(loop, "time", fake)
    monkeypatch.setattr(deadline, "time", fake)
    real = algorithms.make_trainer

    def make(cfg, demo, env=None):
        tr = real(cfg, demo, env)

        def chunk(state):
            clock["offset"] += 100.0
            return tr.train_chunk(state)
        return tr._replace(train_chunk=chunk)

    monkeypatch.setattr(algorithms, "make_trainer", make)
    out = tmp_path / "run"
    assert main([*TINY, "--demo", str(point_demo_path), "--steps", "928", "--out", str(out),
                 "--time-limit", "250"]) == 0
    ck = Checkpointer(out / "checkpoints", keep=None)
    assert ck.latest_step() == 528   # chunks 0 (to 328) and 1 (to 528); 928 was asked for
    ck.close()
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert max(r["env_steps"] for r in rows) == 528 and "eval/return" in rows[-1]


# ------------------------------------------------------------------ fuzzing

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ_FIELDS = ["total_env_steps", "num_envs", "batch_size", "buffer_size", "warmup_steps", "chunk_env_steps",
               "updates_per_env_step", "gamma", "tau", "alpha_pos", "beta", "bc_weight", "actor_lr",
               "actor_filter", "num_demos", "hidden_sizes", "hard_negatives", "variant", "reward_path"]
VALUES = st.one_of(
    st.integers(min_value=-10**12, max_value=10**12), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), -1, 0, 1e400, "nan", "inf", "-1", "1e3", ""]),
    st.text(max_size=8), st.booleans(), st.none(), st.lists(st.integers(-3, 300), max_size=3))


@settings(max_examples=50, deadline=None)
@given(field=st.sampled_from(FUZZ_FIELDS), value=VALUES)
def test_fuzz_config(field, value):
    from tdil_jax.config import Config, ConfigError, make_config

    try:
        cfg = make_config("point", {field: value})
    except ConfigError as e:
        assert "\n" not in str(e)
        return
    assert isinstance(cfg, Config)


ARRAYS = st.lists(st.integers(0, 4), min_size=0, max_size=3).flatmap(
    lambda shape: st.sampled_from([np.float32, np.float64, np.int64, np.bool_, np.uint8, np.complex64]).map(
        lambda dt: (tuple(shape), dt)))
KEYS = ["obs", "action", "reward", "next_obs", "terminated", "truncated", "episode_start", "episode_length",
        "episode_return", "init_qpos", "init_qvel", "junk"]


@settings(max_examples=50, deadline=None)
@given(spec=st.dictionaries(st.sampled_from(KEYS), ARRAYS, max_size=len(KEYS)),
       fill=st.sampled_from([0.0, 1.0, np.nan, np.inf, -3.0]))
def test_fuzz_demo_arrays(tmp_path_factory, spec, fill):
    from tdil_jax import demos

    arrays = {k: np.full(shape, fill if np.issubdtype(dt, np.floating) else 1).astype(dt)
              for k, (shape, dt) in spec.items()}
    p = tmp_path_factory.mktemp("fuzz") / "d.npz"
    np.savez(p, **arrays)
    try:
        d = demos.load(p)
    except demos.DemoError as e:
        assert "\n" not in str(e)
        return
    assert isinstance(d, demos.Demo)


@settings(max_examples=50, deadline=None)
@given(fill=st.sampled_from([np.nan, np.inf, 1e30]), key=st.sampled_from(KEYS[:11]),
       dtype=st.sampled_from([np.float16, np.float32, np.float64, np.int32]))
def test_fuzz_valid_demo_one_array_changed(point_demo_path, tmp_path_factory, fill, key, dtype):
    from tdil_jax import demos

    with np.load(point_demo_path) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    a = arrays[key]
    if a.size:
        a = a.astype(np.float64)
        a.flat[0] = fill
        with np.errstate(over="ignore"):
            arrays[key] = a.astype(dtype) if np.issubdtype(dtype, np.floating) else a
    p = tmp_path_factory.mktemp("fuzz") / "d.npz"
    np.savez(p, **arrays)
    try:
        demos.load(p, obs_size=2, action_size=2)
    except demos.DemoError as e:
        assert "\n" not in str(e)


# ------------------------------------------------------------------ --debug, real process

def test_debug_shows_the_exception(tmp_path):
    from tdil_jax.config import ConfigError

    with pytest.raises(ConfigError, match="alpha"):
        main([*POINT, "--alpha", "1.5", "--debug", "--out", str(tmp_path / "r")])
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
                    reason="root can write anywhere")
def test_out_unwritable_leaves_no_dirs(capsys, tmp_path, point_demo_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        refused(capsys, [*POINT, "--demo", str(point_demo_path), "--out", str(ro / "a" / "b")], "cannot be written")
        assert not (ro / "a").exists()
    finally:
        ro.chmod(0o700)


def test_cli_process_stderr_is_one_line(tmp_path, point_demo_path):
    """The real command line (hopper loads brax, which warns): stderr is the one error line."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root), "JAX_PLATFORMS": "cpu"}
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "tdil_jax.train", "--env", "hopper", "--demo", str(point_demo_path),
                        "--out", str(out), "--quiet"], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "obs_size" in p.stderr, p.stderr
    assert not out.exists()


# ------------------------------------------------------------------ the expert CLI

@pytest.mark.parametrize("argv,words", [
    (["--env", "hoper"], ["hoper", "known"]),
    (["--env", "point", "--steps", "0"], ["total_env_steps", "positive"]),
    (["--env", "point", "--num-envs", "-1"], ["num_envs", "positive"]),
    (["--env", "point", "--set", "buffer_size=0"], ["buffer_size", "positive"]),
    (["--env", "point", "--set", "nonsense=1"], ["unknown config field", "nonsense"]),
    (["--env", "point", "--set", "gamma=high"], ["gamma", "not a valid float"]),
    (["--env", "point", "--collect", "-2"], ["collect"]),
])
def test_expert_bad_flags_refused(capsys, out, argv, words):
    from tdil_jax import expert

    refused(capsys, [*argv, "--quiet", "--out", str(out)], *words, out=out, cli_main=expert.main)


def test_expert_resume_of_a_tdil_run_refused(capsys, tmp_path):
    from tdil_jax import expert

    run = tmp_path / "tdil_run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "tdil", "config": {"env": "point"}}))
    before = sorted(p.name for p in run.rglob("*"))
    refused(capsys, ["--resume", str(run), "--quiet"], "'tdil'", "not by this command", cli_main=expert.main)
    assert sorted(p.name for p in run.rglob("*")) == before


@pytest.mark.parametrize("flags,named", [
    (["--env", "hopper"], "--env"), (["--set", "batch_size=8"], "--set"),
    (["--alpha", "0.5", "--seed", "3"], "--seed"), (["--seeds", "2"], "--seeds"),
])
def test_resume_refuses_flags_that_would_change_the_saved_config(capsys, tmp_path, flags, named):
    from tdil_jax import expert

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "tdil+bc", "config": {"env": "point"}}))
    before = sorted(p.name for p in run.rglob("*"))
    line = refused(capsys, ["--resume", str(run), *flags, "--quiet"], "saved config", named, "drop")
    assert sorted(p.name for p in run.rglob("*")) == before and "--steps" in line
    if "--seeds" not in flags and "--alpha" not in flags:
        assert expert.main(["--resume", str(run), *flags, "--quiet"]) == 2
