"""The figure of a multistep_hopper.py result: per program (k = 1 against the k set), mean ±
std over seeds of the normalised evaluation return against env steps, and the transition
discriminators' hard-negative accuracy per k (a drop for k > 1 would mean reversed k-step
pairs are reachable, docs/MULTISTEP.md §3).

    python bench/multistep_hopper_figure.py RUNS_DIR RESULT.json --out FIGURE.png
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def curves(metrics: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env steps [N], values [N, runs]) of `key` from a sweep's metrics.jsonl (rows with a seed)."""
    by_step: dict[int, dict[int, float]] = defaultdict(dict)
    for line in metrics.read_text().splitlines():
        row = json.loads(line)
        if key in row:
            by_step[int(row["env_steps"])][int(row["seed"])] = float(row[key])
    steps = sorted(s for s, v in by_step.items() if len(v) == max(map(len, by_step.values())))
    return np.array(steps), np.array([[by_step[s][i] for i in sorted(by_step[s])] for s in steps])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs_dir", type=Path, help="multistep_hopper.py's --runs-dir (program0, program1, ...)")
    p.add_argument("result", type=Path, help="its multistep_<env>.json")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    rec = json.loads(args.result.read_text())

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # each program's directory, matched by its k set (the JSON's programs are not in run order)
    dirs = {tuple(json.loads((d / "config.json").read_text())["config"].get("multistep_ks") or ()): d
            for d in sorted(args.runs_dir.glob("program*"))}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained")
    for i, (name, prog) in enumerate(sorted(rec["programs"].items(), key=lambda kv: len(kv[1]["config"]
                                                                                     .get("multistep_ks") or ()))):
        metrics = dirs[tuple(prog["config"].get("multistep_ks") or ())] / "metrics.jsonl"
        x, y = curves(metrics, "eval/normalized_return")
        mu, sd = y.mean(1), y.std(1)
        axes[0].fill_between(x, mu - sd, mu + sd, color=f"C{i}", alpha=0.2, lw=0)
        axes[0].plot(x, mu, color=f"C{i}", marker="o", label=f"{name} ({y.shape[1]} seeds)")
        ks = prog["config"].get("multistep_ks") or [1]    # k = 1 keeps td_loss's names
        keys = ["td/acc_hard" if k == 1 else f"td/k{k}/acc_hard" for k in ks]
        for j, key in enumerate(keys):
            xs, a = curves(metrics, key)
            if len(xs):
                axes[1].plot(xs, a.mean(1), color=f"C{i}", ls=("-", "--", ":", "-.")[j % 4],
                             label=f"{name}: {key}")
    axes[0].axhline(1.0, color="k", lw=0.8, ls=":")
    axes[0].set(xlabel="env steps per seed", ylabel="return / demo return",
                title=f"{rec['env']} tdil+bc, one demo, {rec['card']}")
    axes[1].set(xlabel="env steps per seed", ylabel="accuracy on reversed pairs (mean over seeds)",
                title="transition discriminators: hard negatives")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
