"""Is the replay batch's Q the reward's or the temperature's? The logged Q against α, one point per
seed and logged step, for TDIL+BC runs (issue 44: the runaway temperature).

With SAC's soft target y = r + γ (Q' - α log π'), a Q made of R_TDIL is bounded by
max R_TDIL / (1 - γ) whatever α is; a Q that scales with α is the entropy term's. The figure
draws Q / α against env steps per run, the table prints it with R_TDIL / (1 - γ) beside it.

    python bench/q_alpha_figure.py hopper=bench/results/hopper_long/hopper/tdil_ae \
        walker2d=... --every 20000 --out q_alpha.md --png q_alpha.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.run.rundir import RunDir  # noqa: E402


def rows_of(run: Path) -> list[dict]:
    """The training rows (those that carry α and Q) of a run's metrics.jsonl."""
    return [r for r in RunDir(run).metrics() if "alpha" in r and "q" in r]


def gamma_of(run: Path) -> float:
    return float(RunDir(run).config(state=False).gamma)


def table(named: dict[str, Path], every: int) -> str:
    lines = ["| run | env steps | seed | α | replay Q | Q / α | R_TDIL (agent) / (1 − γ) |",
             "|---|---|---|---|---|---|---|"]
    for name, run in named.items():
        g = gamma_of(run)
        for r in rows_of(run):
            if r["step"] % every == 0:
                lines.append(f"| {name} | {r['step']:,} | {r['seed']} | {r['alpha']:.2f} | {r['q']:,.0f} | "
                             f"{r['q'] / r['alpha']:,.0f} | {r['reward/agent'] / (1 - g):,.0f} |")
    return "\n".join(lines) + "\n"


def figure(named: dict[str, Path], png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, (name, run) in enumerate(named.items()):
        rows, g = rows_of(run), gamma_of(run)
        for j, seed in enumerate(sorted({r["seed"] for r in rows})):
            mine = [r for r in rows if r["seed"] == seed]
            steps = [r["step"] for r in mine]
            kw = dict(color=f"C{i}", alpha=0.8, label=name if j == 0 else None)
            axes[0].plot(steps, [r["alpha"] for r in mine], **kw)
            axes[1].plot(steps, [r["q"] for r in mine], **kw)
            axes[1].plot(steps, [r["reward/agent"] / (1 - g) for r in mine], color=f"C{i}", ls=":", alpha=0.6)
    axes[0].set(yscale="log", xlabel="env steps", ylabel="α", title="temperature, each seed")
    axes[1].set(yscale="symlog", xlabel="env steps", ylabel="Q",
                title="replay Q (solid) and R_TDIL(agent) / (1 − γ) (dotted)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", metavar="NAME=RUN_DIR")
    p.add_argument("--every", type=int, default=20_000, help="table rows at multiples of this step")
    p.add_argument("--out", type=Path, default=None, help="write the table here (markdown)")
    p.add_argument("--png", type=Path, default=None, help="write the figure here")
    a = p.parse_args()
    named = {}
    for spec in a.runs:
        name, sep, path = spec.partition("=")
        if not sep or not (Path(path) / "metrics.jsonl").is_file():
            p.error(f"{spec!r}: give NAME=RUN_DIR, a run directory with metrics.jsonl")
        named[name] = Path(path)
    text = table(named, a.every)
    print(text, end="")
    if a.out:
        a.out.write_text(text)
    if a.png:
        figure(named, a.png)


if __name__ == "__main__":
    main()
