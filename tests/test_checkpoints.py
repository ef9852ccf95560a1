"""Exact resume across processes, model selection, the evaluation CLI and rendering."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tdil_jax.io.checkpoint import Checkpointer

from conftest import tiny_cli

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--env", "point", "--quiet", *tiny_cli(checkpoint_every=200)]


def cli(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, "-m", "tdil_jax.train", *args], env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return p


def leaves_of_last_checkpoint(run: Path):
    ck = Checkpointer(run / "checkpoints", keep=None)
    step = ck.latest_step()
    payload = ck._mngr.restore(step)  # raw arrays, no target structure needed
    return step, {k: np.asarray(v) for k, v in payload.items()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory, point_demo_path):
    """One finished tiny run (warm-up + 2 chunks). Exact resume across processes is tested in
    test_kill_resume.py (killed mid-checkpoint, resumed with a raised --steps)."""
    straight = tmp_path_factory.mktemp("resume") / "straight"
    cli(*TINY, "--demo", str(point_demo_path), "--steps", "528", "--out", str(straight))
    return straight, None


def test_selection_and_summary(runs):
    straight, _ = runs
    rows = [json.loads(l) for l in (straight / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in rows if "eval/return" in r]
    sel = json.loads((straight / "selection.json").read_text())
    assert sel["oracle"]["env_steps"] == max(evals, key=lambda r: r["eval/return"])["env_steps"]
    assert sel["blind"]["env_steps"] == max(evals, key=lambda r: r["eval/relative_reward"])["env_steps"]
    (s,) = json.loads((straight / "report.json").read_text())["runs"]
    assert s["blind_decrease_ratio"] == pytest.approx((s["blind_return"] - s["oracle_return"])
                                                      / abs(s["oracle_return"]))
    for which in ("oracle", "blind", "last"):
        assert Checkpointer(straight / f"best_{which}", keep=1).latest_step() is not None


def test_resume_refuses_other_runs(tmp_path, capsys):
    from tdil_jax.train import main

    (tmp_path / "config.json").write_text(json.dumps({"algo": "sac-expert", "config": {"env": "point"}}))
    (tmp_path / "checkpoints").mkdir()
    assert main(["--resume", str(tmp_path)]) == 2
    assert "made by 'sac-expert'" in capsys.readouterr().err


def test_evaluate_cli(runs, tmp_path, capsys):
    from tdil_jax.evaluate import main

    straight, _ = runs
    out = tmp_path / "ev.json"
    assert main([str(straight), "--which", "oracle", "--episodes", "3", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert len(r["returns"]) == 3 and r["env_steps"] == json.loads(
        (straight / "selection.json").read_text())["oracle"]["env_steps"]
    assert 0 < r["relative_reward"] and "relative reward" in capsys.readouterr().out
    assert main([str(straight), "--which", "best"]) == 2


def test_render_frames_not_blank(tmp_path):
    from tdil_jax.envs import make_env
    from tdil_jax.io.video import render_frames, write_mp4

    env = make_env("hopper")
    model = env.sys.mj_model
    q = np.stack([model.qpos0, model.qpos0 + 0.1])
    qd = np.zeros((2, model.nv))
    frames = render_frames(env, q, qd, height=48, width=64)
    assert frames.shape == (2, 48, 64, 3)
    for f in frames:
        assert f.std() > 5.0 and len(np.unique(f.reshape(-1, 3), axis=0)) > 10  # not one colour
    assert not np.array_equal(frames[0], frames[1])
    path = write_mp4(tmp_path / "v.mp4", frames, fps=10)
    import imageio.v2 as imageio
    assert len(imageio.mimread(path)) == 2


def test_resume_from_another_build_names_the_versions(runs, tmp_path, capsys):
    """A checkpoint that does not fit this build's train state (mujoco-mjx 4.2 changed MJX
    data's fields) is refused in one line that names the versions that changed; the run
    directory is left as it was."""
    import shutil

    import jax.numpy as jnp

    from tdil_jax.train import main

    straight, _ = runs
    run = tmp_path / "other_build"
    shutil.copytree(straight, run)
    saved = json.loads((run / "config.json").read_text())
    assert saved["versions"]["mujoco-mjx"]  # recorded at the start of every run
    saved["versions"]["mujoco-mjx"] = "0.0.1"
    (run / "config.json").write_text(json.dumps(saved))
    ck = Checkpointer(run / "checkpoints", keep=None)
    ck.save(ck.latest_step() + 1000, {"a": jnp.ones(3)})  # the newest checkpoint: another structure
    before = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert main(["--resume", str(run)]) == 2
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
    assert len(err) == 1 and "does not fit the train state of this build (other leaves)" in err[0], err
    assert "mujoco-mjx 0.0.1 -> " in err[0] and "start a new run" in err[0]
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == before


def test_resume_forgets_the_lost_timeline(runs, tmp_path):
    """A process killed after an evaluation but before the next full checkpoint leaves a
    selection, policies/ and best_*/ from evaluations the resume will redo. The resume goes on
    from the selection as of its checkpoint: what the lost timeline selected is forgotten."""
    import shutil

    straight, _ = runs
    run = tmp_path / "killed"
    shutil.copytree(straight, run)
    ck = Checkpointer(run / "checkpoints", keep=None)
    *_, resume_at, lost = ck.all_steps()
    ck.drop_after(resume_at)  # as if killed before the last checkpoint was written
    sel = json.loads((run / "selection.json").read_text())
    sel["oracle"].update(value=1e9, env_steps=lost)  # what the lost timeline had selected
    (run / "selection.json").write_text(json.dumps(sel))
    cli("--resume", str(run), "--quiet")
    evals = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in evals if "eval/return" in r]
    sel = json.loads((run / "selection.json").read_text())
    assert len({r["env_steps"] for r in evals}) == len(evals) and evals[-1]["env_steps"] == lost
    assert sel["oracle"]["value"] == max(r["eval/return"] for r in evals)
    assert Checkpointer(run / "best_oracle", keep=None).latest_step() == sel["oracle"]["env_steps"]
    assert Checkpointer(run / "policies", keep=None).all_steps() == [r["env_steps"] for r in evals]
