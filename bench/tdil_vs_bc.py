"""TDIL+BC (a sweep of one setting, several seeds, one program) against BC (the same seeds and
steps, a second program) on one task, nominal and robust evaluation, one JSON (issue 28/29).

    python bench/tdil_vs_bc.py --out OUT --env hopper --seeds 3 --steps 102400 \
        --sweep q_norm=0,2.5 --tdil-time-limit 330 --bc-time-limit 120 [--set FIELD=VALUE ...]
    python bench/tdil_vs_bc.py --out OUT --env hopper --seeds 3 --steps 3000000 --config reference \
        --no-bc --tdil-time-limit 450 --set eval_every=10000     # the authors' setting, one call

Each program is `python -m tdil_jax.train` with the same --set flags (BC ignores TDIL's);
`--time-limit` stops each cleanly after the chunk that passes it. OUT/tdil_vs_bc.json (card,
commit, commands, each program's results table: final / oracle / blind normalised returns and
each robust protocol, mean ± std over seeds) is rewritten after every program, and each
program's metrics.jsonl is copied to OUT every 20 s, so a killed run still leaves its curve.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path


def commit() -> str:
    env = os.environ.get("TDIL_COMMIT")
    if env:
        return env
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def card() -> str:
    try:
        import jax

        return str(jax.devices()[0].device_kind)
    except Exception:  # noqa: BLE001 - the JSON says so instead
        return "unknown"


def copier(pairs, stop: threading.Event):
    while not stop.wait(20):
        for src, dst in pairs:
            if Path(src).is_file():
                shutil.copyfile(src, dst)


def main(argv=None) -> int:
    from tdil_jax.run.results import format_table
    from tdil_jax.run.rundir import RunDir

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--runs-dir", default=None, help="where the run directories go (default OUT/runs)")
    p.add_argument("--env", default="hopper")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=102_400)
    p.add_argument("--sweep", default=None, help="TDIL+BC's sweep, e.g. q_norm=0,2.5 (default: none)")
    p.add_argument("--tdil-time-limit", type=float, default=None)
    p.add_argument("--bc-time-limit", type=float, default=None)
    p.add_argument("--no-bc", action="store_true")
    p.add_argument("--no-tdil", action="store_true", help="BC only (its TDIL+BC ran in another command)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--cpu", action="store_true", help="the --cpu preset under the --set flags")
    p.add_argument("--config", default=None, metavar="NAME|FILE",
                   help="a named config (e.g. reference: the authors' setting) instead of a preset flag")
    args = p.parse_args(argv)
    out = Path(args.out)
    runs = Path(args.runs_dir or out / "runs")
    out.mkdir(parents=True, exist_ok=True)
    sets = [a for kv in args.set for a in ("--set", kv)]
    if args.config and args.cpu:
        p.error("--config and --cpu: pass one (or --config cpu+NAME for the CPU preset under NAME)")
    preset = ["--config", args.config] if args.config else ["--cpu"] if args.cpu else ["--gpu-preset"]
    base = [sys.executable, "-m", "tdil_jax.train", "--env", args.env, "--seeds", str(args.seeds),
            "--steps", str(args.steps), "--quiet", *preset, *sets]
    programs = {} if args.no_tdil else {
        "tdil+bc": [*base, *(["--sweep", args.sweep] if args.sweep else []), "--out", str(runs / "tdil"),
                    *(["--time-limit", str(args.tdil_time_limit)] if args.tdil_time_limit else [])]}
    if not args.no_bc:
        programs["bc"] = [*base, "--algo", "bc", "--out", str(runs / "bc"),
                          *(["--time-limit", str(args.bc_time_limit)] if args.bc_time_limit else [])]
    result = {"card": card(), "commit": commit(), "command": " ".join(["bench/tdil_vs_bc.py", *(argv or sys.argv[1:])]),
              "commands": {k: " ".join(v[1:]) for k, v in programs.items()}, "programs": {}}
    stop = threading.Event()
    pairs = [(runs / ("tdil" if k == "tdil+bc" else k) / "metrics.jsonl", out / f"{k.replace('+', '_')}_metrics.jsonl")
             for k in programs]
    threading.Thread(target=copier, args=(pairs, stop), daemon=True).start()
    for name, cmd in programs.items():
        t0 = time.time()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        d = runs / ("tdil" if name == "tdil+bc" else name)
        res = RunDir(d).report() if RunDir(d).has_report() else {}
        result["programs"][name] = {"rc": proc.returncode, "wall_s": time.time() - t0,
                                    "stderr_tail": proc.stderr[-3000:], "env_steps": res.get("env_steps"),
                                    "table": res.get("table"),
                                    "runs": res.get("runs"), "compile_s": res.get("compile_s")}
        for src, dst in pairs:
            if Path(src).is_file():
                shutil.copyfile(src, dst)
        (out / "tdil_vs_bc.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
        text = format_table(res["table"], res.get("sweep_field")) if res.get("table") else proc.stderr[-1500:]
        result["programs"][name]["table_text"] = text
        (out / "tdil_vs_bc.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
        print(f"{name}: rc {proc.returncode}, {time.time() - t0:.0f} s\n{text}", file=sys.stderr, flush=True)
    stop.set()
    return 0


if __name__ == "__main__":
    sys.exit(main())
