"""The figure of one or more `bench/tdil_vs_bc.py` outputs: for each program (BC, each swept
value of TDIL+BC) the mean ± std over seeds of the normalised return against env steps, nominal
and under each robust protocol, and TDIL+BC's agent / expert D_hat reward ratio (how near the
demo the agent's states are).

    python bench/tdil_vs_bc_figure.py --out bench/results/X/X.png bench/results/X [more dirs]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


from tdil_jax.io.logger import read_jsonl
from tdil_jax.io.plots import band_curves

PANELS = (("eval/normalized_return", "nominal"),
          ("eval/random_start_20/normalized_return", "20 random first actions"),
          ("eval/reset_noise_0.05/normalized_return", "reset noise 0.05"))


def series(out_dir: Path):
    """(label, rows, sweep column or None) for each program's metrics in one output directory."""
    rec = json.loads((out_dir / "tdil_vs_bc.json").read_text())
    found = []
    for name in rec["programs"]:
        path = out_dir / f"{name.replace('+', '_')}_metrics.jsonl"
        if not path.is_file():
            continue
        rows = read_jsonl(path)
        for r in rows:  # the agent / expert reward ratio as its own column
            if "reward/agent" in r and r.get("reward/expert"):
                r["reward_ratio"] = r["reward/agent"] / r["reward/expert"]
        by = next((k for r in rows[:1] for k in r if k.startswith("sweep/")), None)
        found.append((name, rows, by))
    return rec, found


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("dirs", nargs="+")
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS) + 1, figsize=(5 * (len(PANELS) + 1), 4.2), layout="constrained")
    color, card = 0, ""
    keys = (*PANELS, ("reward_ratio", "agent / expert D_hat reward"))
    for d in args.dirs:
        rec, found = series(Path(d))
        card = rec.get("card", card)
        for name, rows, by in found:
            values = list(band_curves(rows, by=by))
            for ax, (key, title) in zip(axes, keys):
                ax.set_title(title)
                for value, (xs, mu, sd, n) in band_curves(rows, by=by, y=key).items():
                    label = name if by is None else f"{name}, {by.split('/')[-1]}={value:g}"
                    c = f"C{(color + values.index(value)) % 10}"
                    ax.fill_between(xs, mu - sd, mu + sd, color=c, alpha=0.18, lw=0)
                    ax.plot(xs, mu, color=c, marker="o", ms=3, label=f"{label} ({n} seeds)")
            color += max(1, len(values))
    for ax in axes[:len(PANELS)]:
        ax.axhline(1.0, color="tab:red", ls="--", lw=1)
        ax.set_ylabel("return / demo return")
    for ax in axes:
        ax.set_xlabel("env steps per seed")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"TDIL+BC against BC on MJX hopper from the shipped demo ({card}); mean ± std over seeds")
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
