"""bench/equal_steps.py: methods compared at the env steps all of them evaluated, runs labelled
by their seed, and one method's seeds joined from two programs."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import equal_steps  # noqa: E402

KEY = "eval/normalized_return"


def _run_dir(path: Path, seeds: list[int], values: dict[int, list[float]]) -> Path:
    """A run directory as `train --seeds` writes it: rows carry the run index as `seed`."""
    path.mkdir()
    rows = [{"step": s, "env_steps": s, "seed": i, KEY: v} for s, vs in values.items() for i, v in enumerate(vs)]
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (path / "results.json").write_text(json.dumps({"runs": [{"run": i, "seed": s} for i, s in enumerate(seeds)]}))
    return path


def test_joins_seeds_of_two_programs_at_common_steps(tmp_path, capsys):
    a = _run_dir(tmp_path / "a", [0, 1], {10: [0.1, 0.2], 20: [0.3, 0.4]})
    b = _run_dir(tmp_path / "b", [2], {10: [0.5], 20: [0.6], 30: [0.9]})
    c = _run_dir(tmp_path / "c", [0, 1, 2], {20: [0.0, 0.0, 0.3], 30: [1.0, 1.0, 1.0]})
    equal_steps.main([f"x={a}", f"x={b}", f"y={c}", "--png", str(tmp_path / "c.png")])
    out = capsys.readouterr().out
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert "| 20 | 0.30, 0.40, 0.60 | 0.00, 0.00, 0.30 |" in out     # the seeds joined; only step 20 is common
    assert "| 10 |" not in out and "| 30 |" not in out
    assert "| **20, mean ± std** | 0.433 ± 0.125 | 0.100 ± 0.141 |" in out
    named = [("x", equal_steps.read_jsonl(b / "metrics.jsonl"), equal_steps.run_seeds(b))]
    assert list(equal_steps.joined_rows(named, KEY)["x"][30]) == ["seed 2"]   # the seed, not the run index


def test_a_seed_in_two_directories_of_one_name_is_refused(tmp_path):
    a = _run_dir(tmp_path / "a", [0], {10: [0.1]})
    b = _run_dir(tmp_path / "b", [0], {10: [0.2]})
    with pytest.raises(SystemExit, match="seed 0 in two directories"):
        equal_steps.main([f"x={a}", f"x={b}"])
