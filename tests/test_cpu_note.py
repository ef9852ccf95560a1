"""The CPU note: one line before training on a machine without a GPU, priced by the cost model."""

import dataclasses
import os
import subprocess
import sys
import time

import numpy as np

from tdil_jax.run import cpu_note
from tdil_jax.config import make_config

EXPERT = np.random.default_rng(0).normal(size=(40, 11)).astype(np.float32)  # a 40-state stand-in demo


def test_cost_model_counts_reward_pairs_per_path():
    cfg = make_config("hopper")
    c = cpu_note.update_costs(cfg, 11, 3, 1000)
    assert c["reward_pairs"] == 2 * cfg.batch_size * 1000  # 2 batches x N expert states per update
    cpu = make_config("hopper", cpu=True)
    a = cpu_note.update_costs(cpu, 11, 3, 1000)
    # amortised: N pairs per inserted transition plus the relabels, far below the per-batch path
    assert cpu.num_envs * 1000 / cpu.updates_per_iteration <= a["reward_pairs"] < 2 * cpu.batch_size * 1000
    assert cpu_note.update_costs(dataclasses.replace(cfg, algo="bc"), 11, 3, 1000)["reward_pairs"] == 0
    # the split path skips the per-pair first layer
    assert cpu_note.pair_flops(dataclasses.replace(cfg, reward_path="split"), 11) < cpu_note.pair_flops(cfg, 11)


def test_estimate_scales_with_the_run():
    rates = {"mlp_flops_per_s": 1e10, "pairs_per_s": 1e6}
    short = cpu_note.estimate_seconds(make_config("hopper", {"total_env_steps": 100_000}), 11, 3, 1000, rates)
    long = cpu_note.estimate_seconds(make_config("hopper", {"total_env_steps": 1_000_000}), 11, 3, 1000, rates)
    assert long > 9 * short > 0


def test_note_only_for_mjx_tasks_on_cpu():
    assert cpu_note.cpu_note(make_config("point"), 2, 2, EXPERT[:, :2]) is None
    assert cpu_note.cpu_note(make_config("hopper"), 11, 3, EXPERT, backend="gpu") is None
    note = cpu_note.cpu_note(make_config("hopper"), 11, 3, EXPERT)
    assert "\n" not in note and "CPU run" in note
    assert f"--cpu --steps {cpu_note.SHORT_LOOK_STEPS}" in note
    assert any(u in note for u in (" min", " h ", " days", " s "))
    resumed = cpu_note.cpu_note(make_config("hopper"), 11, 3, EXPERT, resumed=True)
    assert "\n" not in resumed and "whole run" in resumed and "what is left" in resumed


def test_physics_bound_env_gets_no_learning_estimate():
    """The door's physics, which the cost model leaves out, dominates on a CPU: the note says so."""
    note = cpu_note.cpu_note(make_config("door"), 39, 28, EXPERT[:, :1].repeat(39, 1))
    assert note.startswith("note: no GPU here") and "door" in note and "physics" in note
    assert "short look" not in note


def _notes_of(argv, tmp_path, count: int):
    """The first `count` 'note:' lines of a fresh `python -m tdil_jax.train ARGV` process, the
    lines before them, and the seconds they took (the process is then killed)."""
    env = {**os.environ, "MUJOCO_GL": "disable"}
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-m", "tdil_jax.train", *argv, "--quiet", "--out", str(tmp_path / "run")],
                         stderr=subprocess.PIPE, text=True, env=env)
    try:
        lines = []
        for line in p.stderr:
            lines.append(line)
            if sum(ln.startswith("note:") for ln in lines) == count:
                break
        elapsed = time.time() - t0
    finally:
        p.kill()
        p.wait()
    return [ln for ln in lines if ln.startswith("note:")], lines, elapsed


def test_train_cli_on_a_cpu_runs_the_cpu_preset_and_says_so(tmp_path):
    """From a fresh process, the README's main command on a machine without an accelerator
    runs the --cpu preset: one line says so and names --gpu-preset, then the ETA line prices
    that preset; within two minutes (here: before compile)."""
    notes, lines, elapsed = _notes_of(["--env", "hopper"], tmp_path, 3)
    assert len(notes) == 3, "".join(lines)
    assert "runs the --cpu preset" in notes[0] and "--gpu-preset" in notes[0]
    # the reward path measured on the spot: bf16 only where this CPU runs it faster
    assert notes[1].startswith("note: reward path split") and "M pairs/s" in notes[1]
    assert any("(cpu config)" in ln and "reward path split" in ln for ln in lines), "".join(lines)
    assert "CPU run" in notes[2] and "at the --cpu preset would take" in notes[2]
    assert "python -m tdil_jax.train --env hopper --cpu --steps" in notes[2]
    assert elapsed < 120


def test_gpu_preset_flag_keeps_the_gpu_sized_preset_on_a_cpu(tmp_path):
    """--gpu-preset: the env's GPU-sized preset, and the ETA line says what it would cost here."""
    notes, lines, _ = _notes_of(["--env", "hopper", "--gpu-preset"], tmp_path, 1)
    assert len(notes) == 1 and "at these settings would take" in notes[0], "".join(lines)
    assert any("(default config)" in ln and "128 envs" in ln for ln in lines), "".join(lines)


def test_faster_reward_path_keeps_bf16_only_where_it_pays(monkeypatch):
    """split_bf16 only when its measured pair rate beats split's by the margin."""
    from tdil_jax.config import make_config

    cfg = make_config("hopper", cpu=True)
    for bf16, want in ((1.0e6, "split"), (1.05e6, "split"), (2.0e6, "split_bf16")):
        monkeypatch.setattr(cpu_note, "measured_rates", lambda c, o, e, bf16=bf16: {
            "pairs_per_s": bf16 if c.reward_path == "split_bf16" else 1.0e6, "mlp_flops_per_s": 1.0})
        assert cpu_note.faster_reward_path(cfg, 11, EXPERT)[0] == want
