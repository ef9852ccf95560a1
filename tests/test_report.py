"""The paper's tables: launch/paper.sh's programs (tdil_jax.paper) and their rendering
(tdil_jax.report), checked against the runs' own results.json on the tiny `main` table."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tdil_jax import paper, report

ROOT = Path(__file__).resolve().parents[1]


def md_rows(text: str) -> list[list[str]]:
    """The cells of the first markdown table in `text` (header first, separator dropped)."""
    lines = [l for l in text.splitlines() if l.startswith("|")]
    first = [lines[0]] + [l for l in lines[2:]]
    end = next((i for i, l in enumerate(first[1:], 1) if l.startswith("|---")), len(first))
    return [[c.strip() for c in l.strip("|").split("|")] for l in first[:end]]


def expected(run_dir: Path, key: str, value: float) -> str:
    """mean ± std over the seeds of `value` of a results.json's per-run `key`."""
    xs = [r[key] for r in json.loads((run_dir / "results.json").read_text())["runs"] if r["value"] == value]
    assert len(xs) == 3 and all(x is not None for x in xs)
    return f"{np.mean(xs):.3f} ± {np.std(xs):.3f}"


def test_report_alpha_table_matches_the_runs(paper_alpha):
    """Four variants (the alpha values) of one program: the returns table and the TD
    accuracy table against the program's results.json and metrics.jsonl."""
    assert report.main([str(paper_alpha)]) == 0
    text = (paper_alpha / "table.md").read_text()
    returns, accs = text.split("Transition-discriminator accuracy")
    rows = md_rows(returns)
    assert rows[0] == ["env", *(f"α = {a:g}" for a in paper.ALPHAS)]
    assert len(rows) == 2 and rows[1][0] == "point"          # one env, four variants
    run_dir = paper_alpha / "point" / "alpha"
    res = json.loads((run_dir / "results.json").read_text())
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
    demo = json.loads((run_dir / "results.json").read_text())["demo_return"]
    assert main[1] == ["point", "–", "–", f"{demo:.0f}"]
    mine = tmp_path / "mine"                             # an unknown table: one column per program and value
    shutil.copytree(paper_alpha, mine, symlinks=True)
    generic = md_rows(report.render(mine))
    assert generic[0] == ["env", *(f"alpha {a:g}" for a in paper.ALPHAS)]
    assert generic[1] == md_rows(report.render(paper_alpha))[1]
    assert report.main([str(tmp_path / "empty")]) == 2


def test_paper_plan_links_shared_programs_and_skips_finished_ones(tmp_path):
    ran = []

    def fake_train(argv):   # writes what a finished program leaves behind
        ran.append(argv)
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        (out / "results.json").write_text("{}")
        return 0

    kw = dict(out_root=tmp_path, train=fake_train, log=lambda *a: None, seeds=2, steps=1000)
    assert paper.run(list(paper.TABLES), ["point"], **kw) == 0
    names = [(Path(a[-1]).parts[-3], Path(a[-1]).name) for a in ran]
    assert names == [("main", "tdil+bc"), ("main", "tdil+irl"), ("ablation", "no_bc"), ("ablation", "no_hard"),
                     ("alpha", "alpha"), ("beta", "beta"), ("demos", "demos2"), ("demos", "demos3")]
    for table, name, target in (("ablation", "tdil+bc", "main/point/tdil+bc"), ("beta", "tdil+bc", "main/point/tdil+bc"),
                                ("blind", "tdil+bc", "main/point/tdil+bc"), ("demos", "demos1", "main/point/tdil+irl")):
        link = tmp_path / table / "point" / name
        assert link.is_symlink() and link.resolve() == (tmp_path / target).resolve()
    assert all(a[a.index("--config") + 1] == "reference" and a[a.index("--steps") + 1] == "1000" for a in ran)
    assert ran[4][ran[4].index("--sweep") + 1] == "alpha_pos=0.5,0.67,0.9,0.99"
    ran.clear()
    assert paper.run(list(paper.TABLES), ["point"], **kw) == 0 and ran == []   # all finished: nothing reruns
    fast = paper.plan(["main"], ["hopper"], out_root="r", fast=True)
    assert all("--config" not in argv and argv[argv.index("--seeds") + 1] == "5" for *_, argv in fast)


def test_paper_sh_dry_run(tmp_path, capsys):
    # the script passes its arguments through (--help exits before anything heavy is imported)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run(["bash", str(ROOT / "launch" / "paper.sh"), "--help"], capture_output=True, text=True,
                       env=env)
    assert p.returncode == 0 and all(t in p.stdout for t in paper.TABLES), p.stderr
    assert paper.main(["demos", "point", "--dry-run", "--out", str(tmp_path), "--", "--demo", "d.npz"]) == 0
    cmds = [l for l in capsys.readouterr().out.splitlines() if l.startswith("python -m tdil_jax.train")]
    assert len(cmds) == 3 and all("--seeds 5 --steps 3000000" in c and c.count("--demo d.npz") == 1 for c in cmds)
    assert [c.split("--num-demos ")[1][0] for c in cmds] == ["1", "2", "3"]
    assert not any(tmp_path.iterdir())            # a dry run writes nothing
    for bad in (["tables", "point"], ["main", "hoper"]):
        with pytest.raises(SystemExit) as e:
            paper.main(bad)
        assert e.value.code == 2
    assert "unknown environment 'hoper'" in capsys.readouterr().err
