"""A run killed with SIGKILL after its first checkpoint resumes to the uninterrupted result."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tdil_jax.checkpoint import Checkpointer

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["-m", "tdil_jax.train", "--env", "point", "--quiet", "--set", "num_envs=4",
        "--set", "chunk_env_steps=200", "--set", "eval_every=2000", "--set", "warmup_steps=128",
        "--set", "episode_length=20", "--set", "hidden_sizes=32,32", "--set", "disc_hidden_sizes=32,32",
        "--set", "batch_size=32", "--set", "checkpoint_every=200", "--steps", "3128"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}


def finished_steps(run: Path) -> list[int]:
    d = run / "checkpoints"
    return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit()) if d.is_dir() else []


def last_leaves(run: Path):
    ck = Checkpointer(run / "checkpoints", keep=None)
    step = ck.latest_step()
    return step, {k: np.asarray(v) for k, v in ck._mngr.restore(step).items()}


def test_sigkill_after_first_checkpoint_then_resume(tmp_path, point_demo_path):
    demo = ["--demo", str(point_demo_path)]
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    p = subprocess.Popen([sys.executable, *ARGS, *demo, "--out", str(killed)], env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not finished_steps(killed) and p.poll() is None and time.time() - t0 < 240:
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    steps_at_kill = finished_steps(killed)
    assert p.returncode == -signal.SIGKILL and steps_at_kill and steps_at_kill[-1] < 3128
    r = subprocess.run([sys.executable, "-m", "tdil_jax.train", "--resume", str(killed), "--quiet"],
                       env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    r = subprocess.run([sys.executable, *ARGS, *demo, "--out", str(straight)], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s1, a = last_leaves(straight)
    s2, b = last_leaves(killed)
    assert s1 == s2 == 3128 and a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_sigkill_during_checkpoint_write_keeps_previous(tmp_path, point_demo_path):
    """Polls the checkpoint folder and SIGKILLs the CLI the moment an unfinished (temporary)
    checkpoint folder appears: the previous checkpoint must still load, and resume finishes."""
    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, *ARGS, "--demo", str(point_demo_path), "--out", str(run)],
                         env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    d, partial, t0 = run / "checkpoints", None, time.time()
    try:
        while p.poll() is None and time.time() - t0 < 240:
            names = os.listdir(d) if d.is_dir() else []
            tmp = [n for n in names if not n.isdigit()]
            if tmp and any(n.isdigit() for n in names):
                partial = tmp
                os.kill(p.pid, signal.SIGKILL)
                break
            time.sleep(0.0005)
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    assert partial and any("tmp" in n for n in partial), f"no checkpoint caught mid-write: {partial}"
    step, leaves = last_leaves(run)
    assert step is not None and step < 3128 and leaves
    ck = Checkpointer(d, keep=None)
    assert ck.all_steps() == finished_steps(run)
    r = subprocess.run([sys.executable, "-m", "tdil_jax.train", "--resume", str(run), "--quiet"],
                       env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert finished_steps(run)[-1] == 3128
