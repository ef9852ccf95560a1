"""A run killed with SIGKILL during a checkpoint write keeps the previous checkpoint and
resumes to the uninterrupted result."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from tdil_jax.io.checkpoint import Checkpointer

from conftest import sigkill_during_a_checkpoint_write, tiny_cli

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["-m", "tdil_jax.train", "--env", "point", "--quiet", *tiny_cli(eval_every=2000, checkpoint_every=200)]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}


def finished_steps(run: Path) -> list[int]:
    d = run / "checkpoints"
    return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit()) if d.is_dir() else []


def last_leaves(run: Path):
    ck = Checkpointer(run / "checkpoints", keep=None)
    step = ck.latest_step()
    return step, {k: np.asarray(v) for k, v in ck._mngr.restore(step).items()}


def kill_during_a_checkpoint_write(run: Path, demo: Path, steps: int):
    """The CLI for `steps` env steps, SIGKILLed while it writes a checkpoint after a finished one."""
    rc, seen, _ = sigkill_during_a_checkpoint_write(
        [*ARGS, "--steps", str(steps), "--demo", str(demo), "--out", str(run)], run / "checkpoints", ENV)
    return rc, seen


def test_sigkill_during_a_checkpoint_write_then_resume(tmp_path, point_demo_path):
    """Killed after its first checkpoint, in the middle of writing a later one: the previous
    checkpoint still loads, and the run resumed in a new process with a raised total
    (--steps) ends bit for bit where an uninterrupted run of that total does."""
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    rc, names = kill_during_a_checkpoint_write(killed, point_demo_path, steps=928)
    assert rc == -signal.SIGKILL and names and any("tmp" in n for n in names), names
    step, leaves = last_leaves(killed)
    assert step is not None and step < 1128 and leaves
    assert Checkpointer(killed / "checkpoints", keep=None).all_steps() == finished_steps(killed)
    r = subprocess.run([sys.executable, "-m", "tdil_jax.train", "--resume", str(killed), "--steps", "1128",
                        "--quiet"],
                       env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    r = subprocess.run([sys.executable, *ARGS, "--steps", "1128", "--demo", str(point_demo_path),
                        "--out", str(straight)],
                       env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s1, a = last_leaves(straight)
    s2, b = last_leaves(killed)
    assert s1 == s2 == 1128 and a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
