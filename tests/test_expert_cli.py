"""The expert CLI end to end on the cheap env: train, resume, collect demos that load."""

import json
import os
import sys
from pathlib import Path

import numpy as np

from tdil_jax import demos
from tdil_jax.expert import main

from conftest import tiny_cli

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from carry_run import main as carry_run  # noqa: E402

ARGS = ["--env", "point", "--quiet", *tiny_cli(checkpoint_every=200)]


def test_expert_trains_resumes_and_collects(tmp_path):
    out = tmp_path / "exp"
    # --time-limit: stopped after the first chunk, evaluated, checkpointed and summarised
    assert main(ARGS + ["--steps", "528", "--out", str(out), "--time-limit", "0.001"]) == 0
    first = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert first[-1]["env_steps"] == 328 and "eval/return" in first[-1]
    assert json.loads((out / "report.json").read_text())["env_steps"] == 328
    carried = tmp_path / "carried"   # resumed below (_carried_resumes)
    assert carry_run([str(out), str(carried)]) == 0
    # as if the first segment had trained for 1000 s: time_s goes on from there after a resume
    (out / "metrics.jsonl").write_text("".join(json.dumps({**r, "time_s": r["time_s"] + 1000}) + "\n" for r in first))
    # resume continues from the saved state to the new total and then collects
    assert main(["--resume", str(out), "--steps", "928", "--collect", "3", "--quiet"]) == 0
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] == 928 and rows[-1]["grad_steps"] == 800
    assert all(r["time_s"] > first[-1]["time_s"] + 1000 for r in rows[len(first):])
    summary = json.loads((out / "report.json").read_text())
    assert summary["wall_clock_s"] > first[-1]["time_s"] + 1000
    assert summary["preset"] == "default" and summary["config"]["total_env_steps"] == 928
    d = demos.load(out / "demo_point.npz", num_demos=3, obs_size=2, action_size=2)
    assert d.num_episodes == 3 and np.all(d.episode_length == 20)
    meta = json.loads((out / "demo_point.json").read_text())
    np.testing.assert_allclose(meta["episode_returns"],
                               [d.episode(i)["reward"].sum() for i in range(3)], rtol=1e-5)
    assert meta["env"] == "point" and "versions" in meta and 128 < meta["expert_env_steps"] <= 928
    assert meta["xla_flags"] == os.environ.get("XLA_FLAGS", "")  # a replay is exact only under the same flags
    # distinct reset keys: different initial states
    assert len({tuple(d.episode(i)["obs"][0]) for i in range(3)}) == 3
    # inside an episode obs[t+1] == next_obs[t], truncated only at the end
    e = d.episode(0)
    np.testing.assert_array_equal(e["obs"][1:], e["next_obs"][:-1])
    assert e["truncated"][-1] and not e["truncated"][:-1].any() and not e["terminated"].any()
    _carried_resumes(carried, out)


def _carried_resumes(carried, original):
    """bench/carry_run.py's copy of a run (no replay buffer, for moving a long run between
    machines): far smaller checkpoint, and `--resume` restores its weights and step counts,
    refills the buffer with a warm-up and trains on to the new total."""
    size = lambda d: sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
    assert size(carried / "checkpoints") < size(original / "checkpoints") / 2  # (3 vs 1 checkpoints too)
    saved = json.loads((carried / "config.json").read_text())
    assert saved["config"]["checkpoint_buffer"] is False and saved["carried_from"]["step"] == 328
    from tdil_jax.io.checkpoint import Checkpointer

    ck = Checkpointer(carried / "checkpoints", keep=None)
    assert ck.all_steps() == [328]
    ck.close()
    assert main(["--resume", str(carried), "--steps", "728", "--quiet"]) == 0
    rows = [json.loads(l) for l in (carried / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows][-3:] == [328, 528, 728] and rows[-1]["grad_steps"] == 600
    assert np.isfinite(rows[-1]["eval/return"]) and np.isfinite(rows[-1]["critic_loss"])


def test_expert_refuses_fresh_run_over_old_checkpoints(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(ARGS + ["--steps", "328", "--out", str(out)]) == 0
    assert main(ARGS + ["--steps", "328", "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    from tdil_jax.train import main as train_main

    for cli_main, bad in ((main, "0"), (train_main, "-5"), (train_main, "inf")):
        fresh = tmp_path / f"refused{bad}"
        assert cli_main(ARGS + ["--time-limit", bad, "--out", str(fresh)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--time-limit" in err[0] and not fresh.exists()
