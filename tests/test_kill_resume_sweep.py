"""A 2-seed program killed with SIGKILL during a checkpoint write resumes to the
uninterrupted program's result (its own file, so the test runner can run it beside the
single-run kill test)."""

import signal
import subprocess
import sys

import numpy as np

from test_kill_resume import ARGS, ENV, kill_during_a_checkpoint_write, last_leaves


def test_sigkill_of_a_sweep_during_its_last_runs_checkpoint_write_then_resume(tmp_path, point_demo_path):
    """A 2-seed program killed while run 1 writes a checkpoint that run 0 already holds:
    resume takes the newest step both runs hold, and each run ends bit for bit where the
    uninterrupted 2-seed program's does."""
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    seeds = ["--seeds", "2"]
    # the uninterrupted program runs alongside (its own process), to save the suite's wall clock
    p = subprocess.Popen([sys.executable, *ARGS, *seeds, "--steps", "1128", "--demo", str(point_demo_path),
                          "--out", str(straight)], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    rc, names = kill_during_a_checkpoint_write(killed, point_demo_path, steps=928, extra=seeds,
                                               watch="run1/checkpoints")
    assert rc == -signal.SIGKILL and names and any("tmp" in n for n in names), names
    r = subprocess.run([sys.executable, "-m", "tdil_jax.train", "--resume", str(killed), "--steps", "1128",
                        "--quiet"], env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-2000:]
    for i in range(2):
        s1, a = last_leaves(straight / f"run{i}")
        s2, b = last_leaves(killed / f"run{i}")
        assert s1 == s2 == 1128 and a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"run{i}/{k}")
