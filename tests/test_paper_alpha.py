"""The paper's alpha program at tiny size (conftest.paper_alpha: `launch/paper.sh alpha`'s one
program, 3 seeds x 4 alpha values vmapped in one program), run once for all of these tests:
the --seeds command line, run i against the single run with seed S + i, and the report's
tables against the runs' own results (one file, so the test runner trains it once)."""

import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from tdil_jax import demos, paper, report
from tdil_jax.config import make_config
from tdil_jax.agent.tdil import make_tdil_trainer

from conftest import PAPER_TINY, paper_extra
from test_sweep import _host, assert_close_leaves


def md_rows(text: str) -> list[list[str]]:
    """The cells of the first markdown table in `text` (header first, separator dropped)."""
    lines = [l for l in text.splitlines() if l.startswith("|")]
    first = [lines[0]] + [l for l in lines[2:]]
    end = next((i for i, l in enumerate(first[1:], 1) if l.startswith("|---")), len(first))
    return [[c.strip() for c in l.strip("|").split("|")] for l in first[:end]]


def expected(run_dir: Path, key: str, value: float) -> str:
    """mean ± std over the seeds of `value` of a report.json's per-run `key`."""
    xs = [r[key] for r in json.loads((run_dir / "report.json").read_text())["runs"] if r["value"] == value]
    assert len(xs) == 3 and all(x is not None for x in xs)
    return f"{np.mean(xs):.3f} ± {np.std(xs):.3f}"


RUN = 10   # of the alpha program: alpha index 10 // 3 = 3 (0.99, the default), seed 4 + 10 % 3 = 5


@pytest.fixture(scope="module")
def cli_seeds(paper_alpha, point_demo_path, tmp_path_factory):
    """The program of the paper's alpha table at tiny size (conftest.paper_alpha:
    `--seeds 3 --seed 4 --sweep alpha_pos=0.5,0.67,0.9,0.99`, 12 runs, 2 chunks of 40 updates
    as EQ) and the single run `--seed 5` of the same command without the sweep."""
    from tdil_jax import paper
    from tdil_jax.train import main

    table = paper.TABLES["alpha"]
    argv = paper.program_argv("alpha", "point", table.programs[0], out_root=paper_alpha.parent,
                              extra=paper_extra(point_demo_path), **PAPER_TINY)
    for flag in ("--seeds", "--sweep"):
        i = argv.index(flag)
        del argv[i:i + 2]
    single = tmp_path_factory.mktemp("cli_seeds") / "single"
    assert main([*argv[:-1], str(single), "--seed", "5"]) == 0
    return paper_alpha / "point" / "alpha", single


def _restore_final(run_dir, cfg_dir, demo_path):
    from tdil_jax.io.checkpoint import Checkpointer

    saved = json.loads((cfg_dir / "config.json").read_text())
    cfg = make_config("point", {k: v for k, v in saved["config"].items() if k != "env"})
    tr = make_tdil_trainer(cfg, demos.load(demo_path, cfg.num_demos, obs_size=2, action_size=2))
    ck = Checkpointer(run_dir / "checkpoints")
    state = ck.restore(None, jax.eval_shape(tr.init, jax.random.PRNGKey(0)))
    ck.close()
    return state


def test_cli_seeds(cli_seeds, point_demo_path):
    out, _ = cli_seeds
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    assert {r["seed"] for r in rows} == set(range(12))
    for s in (0, RUN, 11):
        mine = [r for r in rows if r["seed"] == s]
        assert mine[-1]["env_steps"] >= 208 and "eval/relative_reward" in mine[-1]
        assert mine[-1]["sweep/alpha_pos"] == pytest.approx((0.5, 0.67, 0.9, 0.99)[s // 3])
        assert any((out / f"run{s}" / "checkpoints").iterdir())
    res = json.loads((out / "report.json").read_text())
    assert res["num_runs"] == 12 and [e["value"] for e in res["table"]] == [0.5, 0.67, 0.9, 0.99]
    assert [r["seed"] for r in res["runs"]] == [4, 5, 6] * 4        # every value sees seeds 4, 5, 6
    assert res["preset"] == "default" and res["config"] == json.loads((out / "config.json").read_text())["config"]
    for entry in res["table"]:
        for k in ("final", "oracle", "blind"):
            assert entry[f"{k}_normalized"]["n"] == 3 and np.isfinite(entry[f"{k}_normalized"]["mean"])
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert (out / "learning_curve_alpha_pos=0.5.png").stat().st_size > 1000
    # each run's checkpoint is a single-run TrainState of its own
    got = [_restore_final(out / f"run{s}", out, point_demo_path) for s in (0, 1)]
    assert int(got[0].env_steps) == int(got[1].env_steps) == rows[-1]["env_steps"]
    a0, a1 = (jax.tree_util.tree_leaves(g.sac.actor_params)[-1] for g in got)
    assert not np.array_equal(np.asarray(a0), np.asarray(a1))


def test_cli_seeds_run_i_is_the_single_run_with_seed_root_plus_i(cli_seeds, point_demo_path):
    """Run 10 of `--seeds 3 --seed 4 --sweep alpha_pos=...` (seed 5, alpha 0.99 = the default)
    against the single run `--seed 5`, from the files both commands wrote. The seed of a run
    comes from `run_seeds` alone, with or without a sweep, so this is the `--seeds N` case.
    Bit for bit: the training key, counters, buffer positions and flags (every integer, bool
    and key leaf) after training, and (test_batched_equals_single_runs) every leaf of the
    initial and prefilled state. Float leaves after training: within REL_TOL, not bitwise.
    The vmapped program reduces over [R, B] where the single one reduces over [B], and XLA
    orders such float sums differently (measured on CPU: a jnp.mean / sum over a [64, 32]
    array differs in the last bit under vmap while the matmuls agree), so the trained floats
    of a batched run are 1-ulp-level away from the single run's (<= 6e-8 absolute after 40
    updates on this env) and no setting of the program makes them equal."""
    sweep_dir, single_dir = cli_seeds
    a = _host(_restore_final(sweep_dir / f"run{RUN}", sweep_dir, point_demo_path))
    b = _host(_restore_final(single_dir, single_dir, point_demo_path))
    np.testing.assert_array_equal(a.key, b.key)
    assert float(a.hparams["alpha_pos"]) == float(b.hparams["alpha_pos"]) == np.float32(0.99)
    assert_close_leaves(a, b)        # integers, bools and keys exactly; floats within REL_TOL
    # the recorded configs differ in nothing but the seed (the sweep's is the root seed)
    ca = json.loads((sweep_dir / "config.json").read_text())["config"]
    cb = json.loads((single_dir / "config.json").read_text())["config"]
    assert {k for k in ca if ca[k] != cb[k]} == {"seed"} and (ca["seed"], cb["seed"]) == (4, 5)
    # same evaluations: same steps, same episodes (eval keys from seed 5), returns to rounding
    rows_a = [json.loads(l) for l in (sweep_dir / "metrics.jsonl").read_text().splitlines()]
    rows_a = [r for r in rows_a if r["seed"] == RUN and "eval/return" in r]
    rows_b = [json.loads(l) for l in (single_dir / "metrics.jsonl").read_text().splitlines()]
    rows_b = [r for r in rows_b if "eval/return" in r]
    assert [r["env_steps"] for r in rows_a] == [r["env_steps"] for r in rows_b] and len(rows_b) == 2
    for ra, rb in zip(rows_a, rows_b):
        for k in ("eval/return", "eval/relative_reward", "td/acc_pos", "critic_loss"):
            np.testing.assert_allclose(ra[k], rb[k], rtol=1e-4, err_msg=k)
        assert ra["eval/length"] == rb["eval/length"]


def test_report_alpha_table_matches_the_runs(paper_alpha):
    """Four variants (the alpha values) of one program: the returns table and the TD
    accuracy table against the program's report.json and metrics.jsonl."""
    assert report.main([str(paper_alpha)]) == 0
    text = (paper_alpha / "table.md").read_text()
    returns, accs = text.split("Transition-discriminator accuracy")
    rows = md_rows(returns)
    assert rows[0] == ["env", *(f"α = {a:g}" for a in paper.ALPHAS)]
    assert len(rows) == 2 and rows[1][0] == "point"          # one env, four variants
    run_dir = paper_alpha / "point" / "alpha"
    res = json.loads((run_dir / "report.json").read_text())
    for a, cell, entry in zip(paper.ALPHAS, rows[1][1:], res["table"]):
        t = entry["oracle_normalized"]                          # the program's own summary agrees
        assert cell == expected(run_dir, "oracle_normalized", a) == f"{t['mean']:.3f} ± {t['std']:.3f}"
    acc = md_rows(accs.split("\n", 2)[2])
    assert acc[0][1:4] == ["α = 0.5 (p)", "α = 0.5 (en)", "α = 0.5 (hn)"] and len(acc[0]) == 1 + 3 * 4
    metrics = [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines()]
    last = lambda run, key: [r for r in metrics if r["seed"] == run][-1][key]
    for j, (a, key) in enumerate([(a, k) for a in paper.ALPHAS for k in ("td/acc_pos", "td/acc_easy", "td/acc_hard")]):
        runs = [r["run"] for r in res["runs"] if r["value"] == a]
        assert acc[1][1 + j] == f"{np.mean([last(r, key) for r in runs]):.3f}"
    assert "config default, 3 seeds, 208 env steps" in text
    assert (paper_alpha / "curves_point.png").stat().st_size > 1000


def test_report_blind_main_and_generic_layouts(paper_alpha, tmp_path):
    run_dir = paper_alpha / "point" / "alpha"
    blind = paper.Table("blind", (), (paper.Column("alpha", 0.99, "α = 0.99"),), kind="blind")
    rows = md_rows(report.render(paper_alpha, spec=blind))
    assert rows[0][1:] == [f"α = 0.99: {k}" for k in ("last", "oracle", "blind", "decrease ratio")]
    assert rows[1][1:] == [expected(run_dir, k, 0.99) for k in
                           ("final_normalized", "oracle_normalized", "blind_normalized", "blind_decrease_ratio")]
    main = md_rows(report.render(paper_alpha, "main"))   # no main programs here: dashes, the demo return
    demo = json.loads((run_dir / "report.json").read_text())["demo_return"]
    assert main[1] == ["point", "–", "–", f"{demo:.0f}"]
    mine = tmp_path / "mine"                             # an unknown table: one column per program and value
    shutil.copytree(paper_alpha, mine, symlinks=True)
    generic = md_rows(report.render(mine))
    assert generic[0] == ["env", *(f"alpha {a:g}" for a in paper.ALPHAS)]
    assert generic[1] == md_rows(report.render(paper_alpha))[1]
    assert report.main([str(tmp_path / "empty")]) == 2
