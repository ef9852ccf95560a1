"""The figure of bench/results/hopper_gpu: each hopper_seeds.py JSON given as LABEL=PATH,
mean ± std of the seeds' normalised return against env steps per seed and against wall
clock (compile included), and the run's ms per update against env steps.

    python bench/hopper_gpu_figure.py --out bench/results/hopper_gpu/hopper_gpu.png \
        "128 envs=bench/results/hopper_gpu/stage1_5seeds.json" ...
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("runs", nargs="+", metavar="LABEL=PATH")
    args = p.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.2), layout="constrained")
    for i, spec in enumerate(args.runs):
        label, path = spec.split("=", 1)
        rec = json.load(open(path))
        chunks = rec["run"]["chunks"]
        x = np.array([c["env_steps"] for c in chunks])
        t = np.array([c["wall_clock_s"] for c in chunks]) / 60
        per_seed = np.array([[s["normalized"] for s in c["per_seed"]] for c in chunks])
        mu, sd = per_seed.mean(1), per_seed.std(1)
        n = per_seed.shape[1]
        name = f"{label} ({n} seeds, {rec['card'].split()[1]})"
        for ax, xs in ((axes[0], x), (axes[1], t)):
            ax.fill_between(xs, mu - sd, mu + sd, color=f"C{i}", alpha=0.2, lw=0)
            ax.plot(xs, mu, color=f"C{i}", marker="o", label=name)
        axes[2].plot(x, [c["ms_per_update"] for c in chunks], color=f"C{i}", marker="o", label=name)
    for ax in axes[:2]:
        ax.axhline(1.0, color="tab:red", ls="--", lw=1, label="demo")
        ax.set_ylabel("normalised return (demo = 1)")
    axes[0].set_xlabel("env steps per seed")
    axes[1].set_xlabel("wall clock, compile included (min)")
    axes[1].axvline(10, color="grey", ls=":", lw=1)
    axes[2].set_xlabel("env steps per seed")
    axes[2].set_ylabel("ms per update, all seeds (chunk mean)")
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    fig.suptitle("TDIL+BC on MJX hopper from the shipped demo, one program per line")
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
