"""Collect the CPU hopper runs of issue #22 into one figure and one JSON.

The runs (one seed each, `--cpu` preset, equal env steps), started in the background:

    python -m tdil_jax.train  --env hopper --cpu --out RUNS/tdil --quiet            # TDIL+BC
    python -m tdil_jax.train  --env hopper --cpu --algo bc --out RUNS/bc --quiet    # BC alone
    python -m tdil_jax.expert --env hopper --cpu --out RUNS/sac --quiet             # SAC, true reward

then  python bench/hopper_cpu.py --runs RUNS --out bench/results/hopper_cpu  writes
hopper_cpu.png (normalised return against env steps and against wall clock, and TDIL's
diagnostics: TD accuracies, reward/agent vs reward/expert, actor_filter_kept), hopper_cpu.json
(card, commit, command, config, per-run curves, final / oracle / blind returns) and copies of
each run's config.json, summary.json and metrics.jsonl. Partial runs are read as they stand.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.rundir import RunDir  # noqa: E402

RUNS = {"tdil": "TDIL+BC", "bc": "BC", "sac": "SAC (true reward)"}
DIAG = ("td/acc_pos", "td/acc_easy", "td/acc_hard", "reward/agent", "reward/expert", "actor_filter_kept",
        "bc_loss", "critic_loss", "q_mean", "alpha")


def read_rows(run: Path) -> list[dict]:
    f = run / "metrics.jsonl"
    if not f.is_file():
        return []
    rows = []
    for line in f.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line being written right now
            pass
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--demo-return", type=float, default=None, help="default: the shipped hopper demo's")
    args = p.parse_args()
    runs, out = Path(args.runs), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.demo_return is None:
        from tdil_jax import demos
        demo_return = float(demos.load("hopper", 1).episode_return[0])
    else:
        demo_return = args.demo_return
    started = (runs / "STARTED").read_text().split() if (runs / "STARTED").is_file() else ["unknown", ""]
    rec = {"card": f"cpu ({os.cpu_count()} cores)", "commit": started[0], "started": started[1:],
           "command": " ".join(sys.argv), "demo_return": demo_return, "seeds": 1,
           "note": "one seed per method; the wall clock is shared with other jobs on the same 2 cores "
                   "(see load averages in the logs), so compare methods by env steps", "runs": {}}
    for name in RUNS:
        d = runs / name
        rows = read_rows(d)
        ev = [r for r in rows if "eval/return" in r]
        entry = {"label": RUNS[name],
                 "curve": [{"env_steps": r["env_steps"], "time_s": r.get("time_s"),
                            "return": r["eval/return"], "normalized": r["eval/return"] / demo_return,
                            **{k: r[k] for k in ("eval/relative_reward",) if k in r}} for r in ev],
                 "diagnostics": [{"env_steps": r["env_steps"], **{k: r[k] for k in DIAG if k in r}}
                                 for r in rows]}
        if (d / "config.json").is_file():
            entry["config"] = json.loads((d / "config.json").read_text())
        if RunDir(d).has_report():
            entry["report"] = RunDir(d).report()
        if (d / "metrics.jsonl").is_file():
            shutil.copy(d / "metrics.jsonl", out / f"{name}_metrics.jsonl")
        if ev:
            entry["final_return"] = ev[-1]["eval/return"]
            entry["oracle_return"] = max(r["eval/return"] for r in ev)
            entry["env_steps"] = ev[-1]["env_steps"]
        rec["runs"][name] = entry
    write_json(out / "hopper_cpu.json", rec)
    plot(rec, out / "hopper_cpu.png")
    for name, e in rec["runs"].items():
        s = e.get("summary", {})
        print(f"{e['label']:>18}: {e.get('env_steps', 0):>7,} env steps, final {e.get('final_return', float('nan')):7.1f}"
              f", oracle {e.get('oracle_return', float('nan')):7.1f}, blind {s.get('blind_return')}")


def plot(rec: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    for name, e in rec["runs"].items():
        c = e["curve"]
        if not c:
            continue
        x = [r["env_steps"] for r in c]
        y = [r["normalized"] for r in c]
        axes[0].plot(x, y, marker=".", label=e["label"])
        axes[1].plot([r["time_s"] / 60 for r in c], y, marker=".", label=e["label"])
    for ax, xl in ((axes[0], "env steps"), (axes[1], "wall clock (min, shared 2-core CPU)")):
        ax.axhline(1.0, ls="--", c="k", lw=0.8, label="demo")
        ax.set_xlabel(xl)
        ax.set_ylabel("return / demo return")
        ax.legend()
        ax.grid(alpha=0.3)
    diag = rec["runs"].get("tdil", {}).get("diagnostics", [])
    if diag:
        x = [r["env_steps"] for r in diag]
        for k in ("td/acc_pos", "td/acc_easy", "td/acc_hard", "actor_filter_kept"):
            axes[2].plot(x, [r.get(k, np.nan) for r in diag], label=k)
        axes[2].set_title("TDIL: D accuracies, actor filter")
        axes[2].set_xlabel("env steps")
        axes[2].legend()
        for k in ("reward/agent", "reward/expert"):
            axes[3].plot(x, [r.get(k, np.nan) for r in diag], label=k)
        axes[3].set_title("TDIL: mean reward of agent vs expert batches")
        axes[3].set_xlabel("env steps")
        axes[3].legend()
    fig.suptitle(f"hopper on a 2-core CPU, --cpu preset, one seed each (demo return {rec['demo_return']:.0f})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
