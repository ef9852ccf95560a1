"""Ant expert routes on the 2-core CPU side by side (issue #30): evaluated return against wall
clock and against env steps, one line per run directory (SAC `tdil_jax.expert` or ARS
`tdil_jax.expert_ars`; each row's `time_s` and `env_steps`), the target as a dashed line.

    python bench/ant_expert_figure.py "SAC=bench/results/cpu_ant_expert/carry" \\
        "ARS=bench/results/cpu_ant_ars/ctrl005" --target 3000 --out ant_experts.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tdil_jax.io.logger import read_jsonl  # noqa: E402


def curve(run: Path) -> tuple[list[float], list[float], list[float]]:
    """(hours, env steps, eval return) of a run's evaluation rows; a fork (`expert_ars --fork`)
    from its fork point on, since the rows before are its parent's."""
    cfg = run / "config.json"
    start = json.loads(cfg.read_text()).get("forked_from", {}).get("iteration", 0) if cfg.is_file() else 0
    rows = [r for r in read_jsonl(run / "metrics.jsonl") if "eval/return" in r and r.get("iteration", 0) >= start]
    return ([r["time_s"] / 3600 for r in rows], [r["env_steps"] for r in rows],
            [r["eval/return"] for r in rows])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="NAME=RUN_DIR")
    p.add_argument("--target", type=float, default=None)
    p.add_argument("--title", default="ant experts on 2 CPU cores")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for item in args.runs:
        name, sep, path = item.rpartition("=")  # a name may hold "="
        if not sep:
            p.error(f"{item!r}: expected NAME=RUN_DIR")
        hours, steps, ret = curve(Path(path))
        axes[0].plot(hours, ret, label=name, lw=1.2)
        axes[1].plot(steps, ret, label=name, lw=1.2)
    for ax, xlabel in zip(axes, ("wall clock (h, 2-core CPU)", "env steps")):
        if args.target is not None:
            ax.axhline(args.target, ls="--", c="k", lw=1, label="target")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("evaluated return (MJX ant)")
        ax.grid(alpha=0.3)
    axes[1].set_xscale("log")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(args.title)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
