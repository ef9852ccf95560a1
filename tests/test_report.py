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


def expected(run_dir: Path, key: str) -> str:
    runs = json.loads((run_dir / "results.json").read_text())["runs"]
    xs = [r[key] for r in runs]
    assert len(xs) == 3 and all(x is not None for x in xs)
    return f"{np.mean(xs):.3f} ± {np.std(xs):.3f}"


def test_report_main_table_matches_the_runs(paper_main):
    assert report.main([str(paper_main)]) == 0
    text = (paper_main / "table.md").read_text()
    rows = md_rows(text.split("\n", 2)[2])
    assert rows[0] == ["env", "Ours (R_TDIL + BC)", "Ours (R_agg, β = 0.9)", "demo return"]
    assert len(rows) == 2 and rows[1][0] == "point"          # one env, two variants, the demo
    env = paper_main / "point"
    assert rows[1][1] == expected(env / "tdil+bc", "oracle_normalized")
    assert rows[1][2] == expected(env / "tdil+irl", "oracle_normalized")
    res = json.loads((env / "tdil+bc" / "results.json").read_text())
    t = res["table"][0]["oracle_normalized"]                  # the program's own summary agrees
    assert rows[1][1] == f"{t['mean']:.3f} ± {t['std']:.3f}" and t["n"] == 3
    assert rows[1][3] == f"{res['demo_return']:.0f}"
    assert "config default, 3 seeds, 208 env steps" in text
    assert (paper_main / "curves_point.png").stat().st_size > 1000


def test_report_blind_alpha_and_generic_layouts(paper_main, tmp_path):
    env = paper_main / "point"
    rows = md_rows(report.render(paper_main, "blind"))
    assert rows[0][1:] == [f"Ours (R_TDIL + BC): {k}" for k in ("last", "oracle", "blind", "decrease ratio")]
    assert rows[1][1:] == [expected(env / "tdil+bc", k) for k in
                           ("final_normalized", "oracle_normalized", "blind_normalized", "blind_decrease_ratio")]
    cell = report.load_cells(paper_main)["point"][("tdil+bc", None)]   # the alpha table's accuracies
    rows_j = [json.loads(l) for l in (env / "tdil+bc" / "metrics.jsonl").read_text().splitlines()]
    for key in ("td/acc_pos", "td/acc_hard"):
        assert cell.final_accuracy(key) == [[r for r in rows_j if r["seed"] == s][-1][key] for s in (0, 1, 2)]
    alpha = report.render(paper_main, "alpha")   # no alpha program here: every cell a dash
    assert md_rows(alpha)[1] == ["point"] + ["–"] * len(paper.ALPHAS)
    mine = tmp_path / "mine"                      # an unknown table: one column per program
    shutil.copytree(paper_main, mine, symlinks=True)
    assert [r[:3] for r in md_rows(report.render(mine))] == [["env", "tdil+bc", "tdil+irl"],
                                                             ["point", *md_rows(report.render(paper_main))[1][1:3]]]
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
