"""The paper's tables: launch/paper.sh's plan of programs (tdil_jax.paper) and its dry run.
Their rendering (tdil_jax.report) against a trained program's own results is in
test_paper_alpha.py, beside the other tests of that program."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from tdil_jax import paper

ROOT = Path(__file__).resolve().parents[1]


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


def _part(d: Path, seeds, oracle, env_steps=1000, demo_return=100.0, lr=3e-4, reward_path="split"):
    """A finished program's files, as `tdil_jax.train` writes them: runs numbered 0.., rows by run."""
    import json

    d.mkdir(parents=True)
    runs = [{"run": i, "seed": s, "value": None, "oracle_normalized": o, "final_normalized": o,
             "robust": {"random_start_20": {"oracle_normalized": o / 2}}} for i, (s, o) in enumerate(zip(seeds, oracle))]
    (d / "results.json").write_text(json.dumps({
        "runs": runs, "seeds": len(seeds), "env_steps": env_steps, "demo_return": demo_return, "preset": "cpu",
        "config": {"seed": seeds[0], "actor_lr": lr, "total_env_steps": env_steps, "reward_path": reward_path}}))
    (d / "metrics.jsonl").write_text("".join(
        json.dumps({"step": t, "env_steps": t, "seed": i, "eval/normalized_return": o * t / env_steps,
                    "eval/random_start_20/normalized_return": o * t / env_steps / 2}) + "\n"
        for t in (500, env_steps) for i, o in enumerate(oracle)))


def test_report_joins_a_program_run_in_parts_and_refuses_parts_that_differ(tmp_path):
    """Seeds 0, 1 in one program and seed 2 in a second (`--seed 2 --seeds 1`): one column of 3."""
    import numpy as np

    from tdil_jax import report

    table = tmp_path / "cmp"
    _part(table / "hopper" / "bc" / "seeds01", [0, 1], [0.9, 1.0])
    _part(table / "hopper" / "bc" / "seed2", [2], [0.5], reward_path="split_bf16")   # a compute path may differ
    _part(table / "hopper" / "tdil", [0, 1, 2], [0.1, 0.2, 0.3])       # one program, as before
    cells = report.load_cells(table)["hopper"]
    bc = cells[("bc", None)]
    assert sorted(r["seed"] for r in bc.runs) == [0, 1, 2] and len({r["run"] for r in bc.runs}) == 3
    assert sorted(r["seed"] for r in bc.rows if r["env_steps"] == 1000) == sorted(r["run"] for r in bc.runs)
    text = report.render(table)
    want = f"{np.mean([0.9, 1.0, 0.5]):.3f} ± {np.std([0.9, 1.0, 0.5]):.3f}"
    assert f"| hopper | {want} |" in text and "3 seeds" in text and "2 seeds" not in text
    assert f"| hopper | bc | {want} | {np.mean([0.45, 0.5, 0.25]):.3f} ±" in text   # the robust column joins too
    assert report.plot(table)[0].stat().st_size > 1000
    for bad, said in ((dict(seeds=[1], oracle=[0.4]), "seed 1 is in parts seed2 and seeds01"),
                      (dict(seeds=[3], oracle=[0.4], env_steps=500), "parts seed2 and seeds01 trained 500 and 1000 env steps"),
                      (dict(seeds=[3], oracle=[0.4], demo_return=90.0), "used demos of return"),
                      (dict(seeds=[3], oracle=[0.4], lr=1e-3), "differ in actor_lr")):
        shutil.rmtree(table / "hopper" / "bc" / "seed2")
        _part(table / "hopper" / "bc" / "seed2", **bad)
        with pytest.raises(report.ReportError, match=said):
            report.load_cells(table)
