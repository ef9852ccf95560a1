"""One figure of several `python -m tdil_jax.train --seeds N` run directories side by side: for
each (a lever's program, BC, the base) its seeds and their mean ± std against env steps, with
the logs that must not move when only the lever changes (α, entropy, BC MSE) and the agent's
R_TDIL beside the expert's.

    python bench/levers_figure.py --out bench/results/hopper_textbook_levers/levers.png \
        base=bench/results/hopper_textbook_levers/amortised bc=bench/results/hopper_textbook_levers/bc
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tdil_jax.io.plots import plot_curves
from tdil_jax.run.rundir import RunDir

PANELS = ("eval/normalized_return", "eval/random_start_20/normalized_return", "eval/reset_noise_0.05/normalized_return",
          "alpha", "entropy", "bc_mse", ("reward/agent", "reward/expert"))


def rows_of(label: str, path: Path, offset: int) -> list[dict]:
    """The directory's evaluation rows, each labelled (a sweep's value appended: one curve per
    value) and its run id made unique across directories."""
    def setting(r):
        swept = [f"{k[len('sweep/'):]}={r[k]:g}" for k in sorted(r) if k.startswith("sweep/")]
        return f"{label} ({', '.join(swept)})" if swept else label
    return [{**r, "setting": setting(r), "seed": offset + int(r.get("run", r.get("seed")) or 0)}
            for r in RunDir(path).metrics() if "eval/return" in r]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--title", default=None)
    p.add_argument("dirs", nargs="+", metavar="LABEL=DIR")
    a = p.parse_args(argv)
    rows = []
    for i, item in enumerate(a.dirs):
        label, _, path = item.rpartition("=")
        if not (Path(path) / "metrics.jsonl").is_file():
            p.error(f"{item}: no metrics.jsonl in {path}")
        rows += rows_of(label or Path(path).name, Path(path), 1000 * i)
    plot_curves(rows, a.out, x="env_steps", ys=PANELS, title=a.title, group="setting",
                reference={"eval/normalized_return": 1.0})
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
