"""Per-seed evaluations of several runs at the env steps they all reached (a markdown table).

    python bench/equal_steps.py bc=runs/hc_bc tdil+bc=runs/hc_tdil --every 20000 --out table.md --png curves.png

Each NAME=RUN_DIR is a `python -m tdil_jax.train` directory (one run or `--seeds`/`--sweep`
runs, whose rows carry the run's index as `seed`, and `sweep/<field>`; its results.json maps
the index to the run's seed). A NAME given twice joins its directories' runs into one column,
e.g. the seeds 0, 1 of one program and seed 2 of another (`--seed 2`). A cell is the values of one metric at one
evaluation step, one per run of that directory ("a, b, c"); only steps every directory
evaluated are shown (with `--every N`, the first of them in each N env steps, and the last), so methods are compared at equal steps
and seeds. The last row is the mean ± std over seeds at the largest common step.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from tdil_jax.io.logger import read_jsonl
from tdil_jax.run.rundir import RunDir


def run_seeds(run_dir: Path) -> dict[int, int]:
    """{run index: seed} from a run directory's report ({} when it has none)."""
    rd = RunDir(run_dir)
    if not rd.has_report():
        return {}
    return {int(r["run"]): int(r["seed"]) for r in rd.report().get("runs", []) if r.get("run") is not None}


def eval_rows(rows: list[dict], key: str, seeds: dict | None = None) -> dict[int, dict]:
    """{env_steps: {run label: value}} of `key` in a run directory's metric rows (the last row per
    step); a run is labelled by its seed (`seeds`: run index -> seed; default the index)."""
    out: dict[int, dict] = {}
    for r in rows:
        if key in r:
            run = r.get("seed", 0)
            seed = (seeds or {}).get(run, run)
            sweep = ",".join(f"{k[6:]}={v:g}" for k, v in r.items() if k.startswith("sweep/"))
            label = f"{sweep} seed {seed}" if sweep else f"seed {seed}"
            out.setdefault(int(r["env_steps"]), {})[label] = float(r[key])
    return out


def joined_rows(named: list[tuple[str, list, dict]], key: str) -> dict[str, dict[int, dict]]:
    """Per NAME, `eval_rows` of all its directories joined, at the steps where every one of its
    runs evaluated; a seed met twice is an error."""
    per: dict[str, dict[int, dict]] = {}
    for name, rows, seeds in named:
        col = per.setdefault(name, {})
        for step, vals in eval_rows(rows, key, seeds).items():
            clash = set(vals) & set(col.get(step, {}))
            if clash:
                raise SystemExit(f"equal_steps: {name!r} has {sorted(clash)[0]} in two directories; "
                                 "give them different names or seeds")
            col.setdefault(step, {}).update(vals)
    for name, col in per.items():
        every_run = set().union(*col.values()) if col else set()
        per[name] = {step: vals for step, vals in col.items() if set(vals) == every_run}
    return per


def default_keys(rows: list[dict]) -> list[str]:
    """The normalised return, nominal first, then each protocol's, as these rows logged them."""
    seen = {}
    for r in rows:
        seen.update(dict.fromkeys(k for k in r if k.startswith("eval/") and k.endswith("normalized_return")))
    return sorted(seen, key=lambda k: (k != "eval/normalized_return", k))


def table(named: list[tuple[str, list, dict]], key: str, every: int = 0) -> str:
    per = joined_rows(named, key)
    names = list(per)
    common = sorted(set.intersection(*(set(v) for v in per.values())))
    if not common:
        raise SystemExit(f"equal_steps: no evaluation step holds {key!r} in every run directory")
    shown = [s for i, s in enumerate(common) if not every or i == 0 or s // every > common[i - 1] // every
             or s == common[-1]]
    lines = [f"{key}, per run (one value per seed):", "",
             "| env steps | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for s in shown:
        lines.append(f"| {s:,} | " + " | ".join(", ".join(f"{v:.2f}" for v in per[n][s].values())
                                                 for n in names) + " |")
    last = common[-1]
    lines.append(f"| **{last:,}, mean ± std** | " + " | ".join(
        f"{np.mean(list(per[n][last].values())):.3f} ± {np.std(list(per[n][last].values())):.3f}"
        for n in names) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="NAME=RUN_DIR")
    p.add_argument("--keys", default=None, help="comma-separated metrics (default: the normalised "
                   "return, nominal and under each protocol the first directory evaluated)")
    p.add_argument("--every", type=int, default=0, help="show only about every N env steps (and the last)")
    p.add_argument("--out", default=None, help="also write the tables here")
    p.add_argument("--png", default=None, help="also draw the same metrics' curves (mean ± std over "
                   "each name's seeds, a panel per metric) into this PNG")
    p.add_argument("--title", default=None, help="the PNG's title (default: the names)")
    a = p.parse_args(argv)
    named = []
    for spec in a.runs:
        name, sep, d = spec.partition("=")
        if not sep or not (Path(d) / "metrics.jsonl").is_file():
            sys.exit(f"equal_steps: {spec!r} is not NAME=RUN_DIR with a metrics.jsonl")
        named.append((name, read_jsonl(Path(d) / "metrics.jsonl"), run_seeds(Path(d))))
    keys = a.keys.split(",") if a.keys else default_keys(named[0][1])
    text = "\n\n".join(table(named, k, a.every) for k in keys if k) + "\n"
    print(text, end="")
    if a.out:
        Path(a.out).write_text(text)
    if a.png:
        from tdil_jax.io.plots import plot_bands

        rows = [{**r, "column": name, "seed": seeds.get(r.get("seed", 0), r.get("seed", 0))}
                for name, rs, seeds in named for r in rs if any(k in r for k in keys)]
        plot_bands(rows, a.png, by="column", y=[k for k in keys if k], reference=1.0,
                   title=a.title or " vs ".join(dict.fromkeys(n for n, _, _ in named)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
