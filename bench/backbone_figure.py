"""SAC on the true reward, normalised by the shipped demo's return, against env steps: the
product's runs (`bench/sac_backbone.py` run directories, mean and min-max band over seeds),
brax's `sac.train` (`bench/sac_vs_brax.py --brax-only-seeds` JSON) and the C-physics expert's
log (`../shared/demos/<env>.json` "training_log"), with the issue-44 target (0.8 by 150k).
Also writes the table of each curve at the steps they share, as markdown.

    python bench/backbone_figure.py --out bench/results/sac_backbone/hopper.png \
        --product "ours, terminating=bench/results/sac_backbone/hopper_train+eval" \
        --brax "brax, terminating=bench/results/sac_backbone/brax_hopper_train+eval.json" \
        --c-log ../shared/demos/hopper.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos  # noqa: E402


def product_curves(run_dir: Path) -> dict[int, list[float]]:
    """env steps -> the evaluated return of each seed (rows with eval/return)."""
    by = defaultdict(list)
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        r = json.loads(line)
        if "eval/return" in r:
            by[int(r["env_steps"])].append(float(r["eval/return"]))
    return dict(by)


def brax_curves(path: Path) -> dict[int, list[float]]:
    d = json.loads(path.read_text())
    by = defaultdict(list)
    for key, rec in d.items():
        if key.startswith("brax") and isinstance(rec, dict):
            for steps, _, ret in rec.get("curve", []):
                by[int(steps)].append(float(ret))
    return dict(by)


def c_log(path: Path) -> dict[int, list[float]]:
    log = json.loads(path.read_text())["training_log"]
    return {int(r["steps"]): [float(r["eval_return"])] for r in log}


def parse(items):
    out = []
    for item in items or []:
        label, _, path = item.partition("=")
        out.append((label, Path(path)))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--env", default="hopper")
    p.add_argument("--product", action="append", metavar="LABEL=RUN_DIR")
    p.add_argument("--brax", action="append", metavar="LABEL=JSON")
    p.add_argument("--c-log", default=None, help="a shared/demos JSON with the C-physics SAC's training_log")
    p.add_argument("--target", type=float, default=0.8, help="0: no target marker")
    p.add_argument("--target-steps", type=int, default=150_000)
    a = p.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demo_return = float(np.mean(demos.load(a.env).episode_return))
    curves = [(label, product_curves(d)) for label, d in parse(a.product)]
    curves += [(label, brax_curves(f)) for label, f in parse(a.brax)]
    if a.c_log:
        curves.append(("C-physics SAC (1 seed)", c_log(Path(a.c_log))))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    rows = []
    for label, by in curves:
        steps = sorted(by)
        vals = [np.asarray(by[s]) / demo_return for s in steps]
        n = max(len(v) for v in vals)
        mean = np.array([v.mean() for v in vals])
        ax.plot(steps, mean, marker=".", label=f"{label} (n={n})")
        if n > 1:
            ax.fill_between(steps, [v.min() for v in vals], [v.max() for v in vals], alpha=0.2)
        rows.append((label, dict(zip(steps, vals))))
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label=f"demo ({demo_return:.0f})")
    if a.target > 0:   # issue 44 sets one for hopper only
        ax.plot([a.target_steps], [a.target], "r*", ms=12, label=f"target {a.target} by {a.target_steps // 1000}k")
    ax.set_xlabel("env steps")
    ax.set_ylabel("return / demo return")
    ax.set_title(f"SAC on {a.env}'s true reward")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    marks = [20_000, 40_000, 60_000, 80_000, 100_000, 120_000, 140_000, 150_000]
    head = "| curve | " + " | ".join(f"{m // 1000}k" for m in marks) + " |"
    lines = [head, "|" + "---|" * (len(marks) + 1)]
    for label, by in rows:
        cells = []
        for m in marks:
            near = [s for s in by if abs(s - m) <= 5_000]   # the product evaluates at warm-up + k x 10k
            if not near:
                cells.append("–")
                continue
            v = by[min(near, key=lambda s: abs(s - m))]
            cells.append(f"{v.mean():.2f}" + (f" ± {v.std():.2f}" if len(v) > 1 else ""))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    out.with_suffix(".md").write_text(f"normalised by the demo's return {demo_return:.1f}; mean ± std over seeds\n\n"
                                      + table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
