"""Issue 28's lever runs on the CPU, gathered: one JSON and one PNG from their run directories.

    python bench/hopper_levers_cpu.py --out bench/results/hopper_cpu_levers \
        NAME=RUN_DIR [NAME=RUN_DIR ...]

Each RUN_DIR is a `python -m tdil_jax.train ... --seeds/--sweep` (or single-run) directory; its
runs are labelled NAME and, for a sweep, NAME's swept value. Per run and evaluation the JSON
keeps what explains the curve: the normalised return (nominal and under each robust protocol),
Q, alpha, the BC MSE, the reward per step on the agent's and the expert's batches, and the
fraction of agent states the actor filter kept. The PNG draws them against env steps. The
commands that made the runs are in each run directory's config.json (recorded in the JSON).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

KEYS = ("eval/normalized_return", "eval/random_start_20/normalized_return", "eval/reset_noise_0.05/normalized_return",
        "q", "alpha", "bc_mse", "reward/agent", "reward/expert", "actor_filter_kept", "time_s")


def runs_of(name: str, d: Path) -> dict:
    """label -> rows (one per evaluation, the chunk's training means merged in) of one directory."""
    from tdil_jax.io.logger import read_jsonl

    cfg = json.loads((d / "config.json").read_text())
    rows = read_jsonl(d / "metrics.jsonl")
    sweep = cfg.get("sweep") or {}
    field = sweep.get("field")
    label = {}
    for r in cfg.get("runs") or [{"run": None, "value": None, "seed": cfg["config"]["seed"]}]:
        v = r.get("value")
        label[r["run"]] = f"{name}" + ("" if field is None else f" {field}={v:g}") + f" seed {r['seed']}"
    out: dict[str, list] = {}
    for r in rows:
        if "eval/return" not in r:
            continue
        lab = label.get(r.get("seed"), name)
        out.setdefault(lab, []).append({"env_steps": r["env_steps"], **{k: r[k] for k in KEYS if k in r}})
    return {"config": cfg["config"], "algo": cfg.get("algo"), "sweep": sweep or None, "runs": out}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("dirs", nargs="+", metavar="NAME=RUN_DIR")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    res = {"card": "cpu (2 cores, shared by the runs)", "commit": commit,
           "command": " ".join(["bench/hopper_levers_cpu.py", *(argv or sys.argv[1:])]), "programs": {}}
    for spec in args.dirs:
        name, d = spec.split("=", 1)
        res["programs"][name] = runs_of(name, Path(d))
    (out / "hopper_cpu_levers.json").write_text(json.dumps(res, indent=1) + "\n")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = (("eval/normalized_return", "normalised return (nominal)"),
              ("eval/random_start_20/normalized_return", "… 20 random first actions"),
              ("bc_mse", "BC MSE on the demo"), ("q", "Q"), ("alpha", "alpha"),
              ("reward/agent", "reward/agent ÷ reward/expert"))
    fig = Figure(figsize=(11, 10), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2).ravel()
    for ax, (key, title) in zip(axes, panels):
        i = 0
        for prog in res["programs"].values():
            for lab, rows in prog["runs"].items():
                xs = [r["env_steps"] for r in rows if key in r]
                if key == "reward/agent":
                    ys = [r[key] / r["reward/expert"] for r in rows if key in r and r.get("reward/expert")]
                else:
                    ys = [r[key] for r in rows if key in r]
                if xs and len(xs) == len(ys):
                    ax.plot(xs, ys, marker=".", color=f"C{i % 10}", label=lab)
                i += 1
        ax.set_title(title, fontsize="small")
        ax.grid(alpha=0.3)
        if key in ("q", "bc_mse"):
            ax.set_yscale("log")
        if key.startswith("eval/"):
            ax.axhline(1.0, color="tab:red", ls="--", lw=1)
    axes[0].legend(fontsize="x-small")
    fig.supxlabel("env steps")
    fig.suptitle("hopper, --cpu preset: TDIL+BC levers against BC (one CPU, runs sharing its 2 cores)")
    fig.savefig(out / "hopper_cpu_levers.png", dpi=90)
    print(f"wrote {out / 'hopper_cpu_levers.json'} and {out / 'hopper_cpu_levers.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
