"""bench/q_vs_return.py: the soft Monte Carlo return it sets against the critic, and a run
directory's checkpoint measured end to end."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import tiny_cli

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from q_vs_return import main as q_vs_return, soft_returns  # noqa: E402


def test_soft_returns_match_the_sum():
    rng = np.random.default_rng(0)
    r, logp, alpha, gamma = rng.normal(size=7), rng.normal(size=7), 0.3, 0.9
    g = soft_returns(r, logp, alpha, gamma)
    for t in range(7):
        want = r[t] + sum(gamma ** (k - t) * (r[k] - alpha * logp[k]) for k in range(t + 1, 7))
        np.testing.assert_allclose(g[t], want, rtol=1e-12)
    np.testing.assert_allclose(soft_returns(r, logp, 0.0, gamma)[0], sum(gamma ** k * r[k] for k in range(7)))


def test_q_vs_return_reads_a_checkpoint(tmp_path, point_demo_path):
    from tdil_jax.train import main as train

    run = tmp_path / "run"
    assert train(["--env", "point", "--demo", str(point_demo_path), "--seeds", "2", "--steps", "400",
                  "--out", str(run), "--quiet", *tiny_cli(checkpoint_every=400),
                  "--set", "checkpoint_buffer=true"]) == 0
    out = tmp_path / "q.json"
    assert q_vs_return([str(run), "--episodes", "1", "--out", str(out)]) == 0   # the newest checkpoint
    res = json.loads(out.read_text())["results"]
    step = res[0]["step"]
    assert step >= 400 and [(x["run"], x["step"]) for x in res] == [(0, step), (1, step)]
    for x in res:
        assert np.isfinite([x["q_mean"], x["g_mean"], x["demo"]["q_mean"], x["demo"]["g_mean"]]).all()
        assert x["reward_per_step"] >= 0          # R_TDIL is a sum of probabilities
        buf = x["buffer"]                          # log pi on the checkpointed buffer's states
        assert buf["rows"] > 0 and np.isfinite([buf["logp_mean"], buf["logp_newest_10k"]]).all()
        assert np.isclose(buf["entropy_term_per_step"], -x["alpha"] * buf["logp_mean"])
        assert np.isclose(x["entropy_term_per_step"],
                          -x["alpha"] * np.mean([e["logp_mean"] for e in x["episodes"]]))
    with pytest.raises(SystemExit, match="no checkpoint at step 1 "):
        q_vs_return([str(run), "--step", "1"])
