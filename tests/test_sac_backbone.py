"""bench/sac_backbone.py: the product's SAC on the true reward over R seeds in one program,
stopped by --time-limit, carried without its buffers (bench/carry_run.py's R-run layout)
and resumed to a longer total (issue 44's backbone runs move between machines this way)."""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from carry_run import main as carry_run  # noqa: E402
from sac_backbone import main as backbone  # noqa: E402

SMALL = ["--set", "hidden_sizes=32,32", "--set", "batch_size=32", "--set", "warmup_steps=100",
         "--set", "chunk_env_steps=100", "--set", "eval_every=100", "--set", "episode_length=20",
         "--set", "buffer_size=2000", "--set", "checkpoint_every=100", "--set", "eval_episodes=2"]


def _rows(d):
    return [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]


def test_backbone_runs_seeds_in_one_program_carries_and_resumes(tmp_path, point_demo_path):
    out = tmp_path / "bb"
    assert backbone(["--env", "point", "--seeds", "2", "--steps", "300", "--out", str(out), "--quiet",
                     "--time-limit", "0.001", "--demo", str(point_demo_path), *SMALL]) == 0
    rows = _rows(out)
    assert sorted((r["seed"], r["env_steps"]) for r in rows) == [(0, 200), (1, 200)]   # one chunk, each seed
    assert all("eval/normalized_return" in r for r in rows)
    assert rows[0]["eval/return"] != rows[1]["eval/return"]   # two seeds, two runs
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "sac-expert" and [r["seed"] for r in cfg["runs"]] == [0, 1]
    assert cfg["config"]["batch_size"] == 32 and cfg["config"]["num_envs"] == 1   # the textbook's one env
    carried = tmp_path / "carried"
    assert carry_run([str(out), str(carried)]) == 0
    for i in (0, 1):
        assert [p.name for p in (carried / f"run{i}" / "checkpoints").iterdir()] == ["200"]
    assert json.loads((carried / "config.json").read_text())["config"]["checkpoint_buffer"] is False
    assert backbone(["--resume", str(carried), "--steps", "400", "--quiet"]) == 0
    got = sorted((r["seed"], r["env_steps"]) for r in _rows(carried))
    assert got == [(0, 200), (0, 300), (0, 400), (1, 200), (1, 300), (1, 400)]
    assert np.isfinite([r["critic_loss"] for r in _rows(carried) if "critic_loss" in r]).all()
    # carried with its selected models only: evaluable (each run's oracle model), not resumable
    slim = tmp_path / "slim"
    assert carry_run([str(carried), str(slim), "--selected-only"]) == 0
    assert not list(slim.glob("run*/checkpoints")) and not (slim / "policies").exists()
    assert len(list((slim / "best_oracle").iterdir())) == 1   # the newest selected model only
    from tdil_jax import evaluate
    from tdil_jax.run.rundir import RunDir, RunDirError

    assert evaluate.main([str(slim), "--which", "oracle", "--run", "1", "--episodes", "1"]) == 0
    try:
        RunDir(slim).config()
        raise AssertionError("a directory without its train state must not be resumable")
    except RunDirError as e:
        assert "not a run directory" in str(e)
