"""Every run directory under bench/results/ still loads (issue 45): its config through RunDir,
its report (report.json, or an older summary.json / results.json) where it has one, its
selected models where it keeps any (the oracle model through `python -m tdil_jax.evaluate`,
one episode, of the first run in a program's directory; the last model loaded), and each folder of reports through
`python -m tdil_jax.report`. Prints one line per directory and exits 1 if any fails.

    python bench/check_run_dirs.py                 # all of bench/results
    python bench/check_run_dirs.py --no-evaluate   # loading only (no episodes run)
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tdil_jax import evaluate, report  # noqa: E402
from tdil_jax.run.rundir import RunDir  # noqa: E402


def check(d: Path, run_episodes: bool) -> list[str]:
    """What loads in `d` (raises on the first failure)."""
    rd, done = RunDir(d), []
    saved = rd.saved(flag="check", state=False) if rd.holds_run(state=False) else None
    if saved is None:
        import json
        saved = json.loads((d / "config.json").read_text())   # logs only: no state, no models
    done.append(f"config ({saved.get('algo')})")
    if rd.has_report():
        rep = rd.report()
        done.append(f"report ({len(rep.get('runs', []))} runs)")
    if saved.get("algo") == "ars-expert":
        return done + ["(ARS: no evaluate)"]
    for which in ("oracle", "last"):
        if (d / f"best_{which}").is_dir() and any((d / f"best_{which}").iterdir()):
            if run_episodes and which == "oracle":   # one rollout per directory; `last` is loaded only
                argv = [str(d), "--which", which, "--episodes", "1", *(["--run", str(rd.runs[0]["run"])] if rd.runs else [])]
                with contextlib.redirect_stdout(io.StringIO()) as out:
                    rc = evaluate.main(argv)
                if rc != 0:
                    raise RuntimeError(f"evaluate {' '.join(argv)}: exit {rc}")
                done.append(f"evaluate --which {which}: {out.getvalue().splitlines()[0]}")
            elif not run_episodes or which == "last":
                cfg = rd.config(flag="check", state=False)
                from tdil_jax.envs import BatchedEnv, task_env
                b = BatchedEnv(task_env(cfg), 1, cfg.episode_length)
                evaluate.load_selected(rd, which, cfg, b.obs_size, b.action_size, rd.runs[0]["run"] if rd.runs else None)
                done.append(f"{which} model loads")
    return done


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", default=str(ROOT / "bench" / "results"))
    p.add_argument("--no-evaluate", action="store_true")
    a = p.parse_args(argv)
    bad, folders = 0, set()
    for cfg_file in sorted(Path(a.root).rglob("config.json")):
        d = cfg_file.parent
        try:
            print(f"ok   {d.relative_to(a.root)}: " + "; ".join(check(d, not a.no_evaluate)), flush=True)
            if RunDir(d).has_report() and RunDir(d).report().get("algo") != "ars-expert":
                folders.add(d.parent)
        except Exception as e:   # noqa: BLE001 - every failure is reported, then the exit code says so
            bad += 1
            print(f"FAIL {d.relative_to(a.root)}: {type(e).__name__}: {e}", flush=True)
    for f in sorted(folders):
        try:   # report reads <table>/<env>/<program>: the folder's programs as one env of a table
            tmp = Path(tempfile.mkdtemp()) / "table"
            (tmp / f.name).mkdir(parents=True)
            for prog in f.iterdir():
                if prog.is_dir() and RunDir(prog).has_report() and (prog / "config.json").is_file():
                    (tmp / f.name / prog.name).symlink_to(prog.resolve())
            md = report.render(tmp, name=str(f.relative_to(a.root)))
            print(f"ok   report {f.relative_to(a.root)}: {len(md.splitlines())} lines", flush=True)
        except Exception as e:   # noqa: BLE001
            bad += 1
            print(f"FAIL report {f.relative_to(a.root)}: {type(e).__name__}: {e}", flush=True)
    print(f"{bad} failures")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
