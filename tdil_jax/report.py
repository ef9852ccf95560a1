"""Renders the runs of one paper table (`launch/paper.sh`) in the paper's layout.

    python -m tdil_jax.report runs/paper/main          # -> runs/paper/main/table.md, curves_<env>.png

Reads OUT/<table>/<env>/<program>/report.json (and metrics.jsonl) of each program of
`tdil_jax.paper.TABLES[<table>]` (a directory of another name: one column per program and
swept value found). A program run in parts, e.g. `--seeds 2` and later `--seed 2 --seeds 1`,
is one column when its folder holds the parts as subfolders (<program>/<part>/report.json):
their seeds join, and parts of different settings, lengths or demos, or a seed twice, are
refused. A cell is the mean ± std over the seeds of a column of the return
normalised by the demo's return (oracle selection, as the paper's tables; the blind table
shows last, oracle, blind and the decrease ratio (blind − oracle) / oracle; the alpha table
adds the transition discriminator's final accuracies on positives, easy and hard
negatives). The std is over seeds (numpy's, ddof 0, as report.json). One PNG per env:
the normalised-return learning curve, one mean ± std band per column.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from tdil_jax.run import results
from tdil_jax.run.rundir import RunDir
from tdil_jax.paper import TABLES, Column, Table

ACC = (("p", "td/acc_pos"), ("en", "td/acc_easy"), ("hn", "td/acc_hard"))


@dataclasses.dataclass
class Cell:
    """One column of one env: its runs (entries of report.json "runs"), their rows."""
    runs: list
    demo_return: float
    rows: list               # metrics.jsonl rows of these runs
    info: dict               # env_steps, seeds, preset of the program

    def values(self, key: str) -> list[float]:
        return [r[key] for r in self.runs if r.get(key) is not None]

    def protocols(self) -> list[str]:
        """The perturbed evaluation protocols these runs were evaluated under (tdil_jax.envs.protocols)."""
        return list(next((r["robust"] for r in self.runs if r.get("robust")), {}))

    def robust_values(self, name: str, kind: str = "oracle") -> list[float]:
        """Per run, the normalised return of its `kind`-selected model under protocol `name`."""
        return [r["robust"][name][f"{kind}_normalized"] for r in self.runs
                if r.get("robust", {}).get(name, {}).get(f"{kind}_normalized") is not None]

    def final_accuracy(self, key: str) -> list[float]:
        """Per run, `key` in the run's last metrics row that has it (the last chunk's mean)."""
        out = []
        for run in self.runs:
            mine = [r for r in self.rows if r.get("seed") == run["run"] and r.get(key) is not None]
            if mine:
                out.append(max(mine, key=lambda r: r["env_steps"])[key])
        return out


class ReportError(ValueError):
    """The directory holds nothing to render."""


# config fields the parts of one column may differ in: the seed, the length (checked as env steps
# reached instead) and the reward's compute path (the same R_TDIL: faithful = split, split_bf16
# within 2 %; `--cpu` picks the faster on each machine, so a seed added elsewhere may differ)
_PART_FREE = ("seed", "total_env_steps", "reward_path")


def _program_parts(run_dir: Path) -> list[Path]:
    """The run directories of one program: itself, or its parts (subfolders with a report.json,
    e.g. `--seeds 2` and then `--seed 2 --seeds 1` of the same setting)."""
    if RunDir(run_dir).has_report():
        return [run_dir]
    return sorted(p for p in run_dir.iterdir() if RunDir(p).has_report()) if run_dir.is_dir() else []


def _load_program(run_dir: Path, parts: list[Path]) -> tuple[dict, list]:
    """(report.json, metrics rows) of a program, its parts joined: their runs renumbered after one
    another (rows' `seed` column likewise). The parts must be one setting (configs equal but for
    `_PART_FREE`), trained equally long, on one demo, with no seed twice."""
    res, rows, where = None, [], {}
    for part in parts:
        r, m = RunDir(part).report(), RunDir(part).metrics()
        if res is None:
            res, rows = r, m
        else:
            name = lambda q: str(q.relative_to(run_dir))
            first = name(parts[0])
            if r.get("env_steps") != res.get("env_steps"):
                raise ReportError(f"{str(run_dir)!r}: parts {first} and {name(part)} trained {res.get('env_steps')} and "
                                  f"{r.get('env_steps')} env steps; --resume the shorter to the same length")
            cfg_a, cfg_b = res.get("config", {}), r.get("config", {})
            differ = sorted(k for k in set(cfg_a) & set(cfg_b) if k not in _PART_FREE and cfg_a[k] != cfg_b[k])
            if differ:
                raise ReportError(f"{str(run_dir)!r}: parts {first} and {name(part)} differ in {', '.join(differ)}; "
                                  f"the parts of one column must be one setting")
            if float(r["demo_return"]) != float(res["demo_return"]):
                raise ReportError(f"{str(run_dir)!r}: parts {first} and {name(part)} used demos of return "
                                  f"{res['demo_return']:.1f} and {r['demo_return']:.1f}; one column is one demo")
            offset = 1 + max(x["run"] for x in res["runs"])
            res = {**res, "runs": res["runs"] + [{**x, "run": x["run"] + offset} for x in r["runs"]],
                   "seeds": (res.get("seeds") or 0) + (r.get("seeds") or 0)}
            rows = rows + [{**x, "seed": x.get("seed", 0) + offset} for x in m]
        for x in r["runs"]:
            key = (x.get("value"), x.get("seed"))
            if key in where:
                raise ReportError(f"{str(run_dir)!r}: seed {x.get('seed')} is in parts {where[key]} and "
                                  f"{part.name}; a column's seeds must differ")
            where[key] = part.name
    return res, rows


def load_cells(table_dir) -> dict[str, dict[tuple, Cell]]:
    """{env: {(program, swept value or None): Cell}} of every finished program under table_dir
    (a program in parts is one column over all of them: `_program_parts`)."""
    out: dict[str, dict[tuple, Cell]] = {}
    for env_dir in sorted(p for p in Path(table_dir).iterdir() if p.is_dir()):
        for run_dir in sorted(env_dir.iterdir()):
            parts = _program_parts(run_dir)
            if not parts:
                continue
            res, rows = _load_program(run_dir, parts)
            info = {"env_steps": res.get("env_steps"), "seeds": res.get("seeds"), "preset": res.get("preset")}
            groups: dict = {}
            for run in res["runs"]:
                groups.setdefault(run.get("value"), []).append(run)
            for value, runs in groups.items():
                ids = {r["run"] for r in runs}
                out.setdefault(env_dir.name, {})[(run_dir.name, value)] = Cell(
                    runs, float(res["demo_return"]), [r for r in rows if r.get("seed") in ids], info)
    return out


def table_spec(name: str, cells: dict) -> Table:
    """The paper's layout of table `name`, or one column per program and value found."""
    if name in TABLES:
        return TABLES[name]
    keys = sorted({k for env_cells in cells.values() for k in env_cells},
                  key=lambda k: (k[0], -np.inf if k[1] is None else k[1]))
    cols = tuple(Column(p, v, p if v is None else f"{p} {v:g}") for p, v in keys)
    return Table(f"{name}: normalised return, oracle selection", (), cols)


def mean_std(xs) -> str:
    """A cell: mean ± std of the finite values, '–' where there are none."""
    return results.format_mean_std(results.mean_std([x for x in xs if x is not None and np.isfinite(x)]), "–")


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def render(table_dir, name: Optional[str] = None, spec: Optional[Table] = None) -> str:
    """The markdown of the table in `table_dir` in the layout of table `name` (default: the
    directory's name), or of `spec` if given."""
    table_dir = Path(table_dir)
    cells = load_cells(table_dir) if table_dir.is_dir() else {}
    if not cells:
        raise ReportError(f"{str(table_dir)!r} holds no finished runs (<env>/<program>/report.json); "
                          f"run launch/paper.sh first")
    spec = spec or table_spec(name or table_dir.name, cells)
    envs = sorted(cells)
    get = lambda env, col: cells[env].get((col.program, col.value))
    parts = [f"### {spec.title}", ""]
    if spec.kind == "blind":
        header = ["env"]
        for col in spec.columns:
            header += [f"{col.header}: {k}" for k in ("last", "oracle", "blind", "decrease ratio")]
        body = []
        for env in envs:
            row = [env]
            for col in spec.columns:
                c = get(env, col)
                keys = ("final_normalized", "oracle_normalized", "blind_normalized", "blind_decrease_ratio")
                row += ["–"] * 4 if c is None else [mean_std(c.values(k)) for k in keys]
            body.append(row)
    else:
        header = ["env", *(c.header for c in spec.columns)] + (["demo return"] if spec.demo_column else [])
        body = []
        for env in envs:
            row = [env]
            for col in spec.columns:
                c = get(env, col)
                cell = "–" if c is None else mean_std(c.values("oracle_normalized"))
                if c is not None and spec.kind == "demos":
                    cell += f" (demo {c.demo_return:.0f})"
                row.append(cell)
            if spec.demo_column:
                demo = {round(c.demo_return, 6) for c in cells[env].values()}
                row.append(", ".join(f"{d:.0f}" for d in sorted(demo)))
            body.append(row)
    parts.append(_markdown(header, body))
    if spec.kind == "alpha":
        acc_header = ["env", *(f"{c.header} ({k})" for c in spec.columns for k, _ in ACC)]
        acc_body = []
        for env in envs:
            row = [env]
            for col in spec.columns:
                c = get(env, col)
                row += ["–"] * len(ACC) if c is None else [
                    "–" if not c.final_accuracy(key) else f"{np.mean(c.final_accuracy(key)):.3f}"
                    for _, key in ACC]
            acc_body.append(row)
        parts += ["", "Transition-discriminator accuracy at the end of training (mean over seeds; p positives, "
                      "en easy negatives, hn hard negatives):", "", _markdown(acc_header, acc_body)]
    names = sorted({n for env_cells in cells.values() for c in env_cells.values() for n in c.protocols()})
    if names:   # a column per perturbed protocol, beside the nominal one, for the same models
        r_header = ["env", "method", "nominal", *names]
        r_body = []
        for env in envs:
            for col in spec.columns:
                c = get(env, col)
                if c is not None:
                    r_body.append([env, col.header, mean_std(c.values("oracle_normalized")),
                                   *(mean_std(c.robust_values(n)) for n in names)])
        parts += ["", "Robust evaluation: the same oracle-selected models, normalised return nominally and "
                      "under each perturbed protocol (random_start_K: K uniform random first actions; "
                      "reset_noise_S: reset noise scale S; the same reset keys as the nominal episodes):",
                  "", _markdown(r_header, r_body)]
    infos = {(i["preset"], i["seeds"], i["env_steps"]) for env_cells in cells.values()
             for i in (c.info for c in env_cells.values())}
    setting = "; ".join(f"config {p}, {s} seeds, {n:,} env steps" for p, s, n in sorted(infos, key=str))
    parts += ["", f"Mean ± std over seeds of the return divided by the demo's return ({setting}). "
                  f"A dash: no finished run."]
    return "\n".join(parts) + "\n"


def plot(table_dir, name: Optional[str] = None) -> list[Path]:
    """curves_<env>.png: the normalised-return curve of each column, mean ± std over seeds, in a
    panel beside each robust protocol's (the same evaluations under that perturbation)."""
    from tdil_jax.io.plots import plot_bands

    table_dir = Path(table_dir)
    cells = load_cells(table_dir)
    spec = table_spec(name or table_dir.name, cells)
    written = []
    for env in sorted(cells):
        rows, protocols = [], {}
        for col in spec.columns:
            c = cells[env].get((col.program, col.value))
            if c is not None:
                rows += [{**r, "column": col.header} for r in c.rows if "eval/normalized_return" in r]
                protocols.update(dict.fromkeys(c.protocols()))
        if rows:
            keys = ["eval/normalized_return", *(f"eval/{p}/normalized_return" for p in protocols)]
            written.append(plot_bands(rows, table_dir / f"curves_{env}.png", by="column", y=keys,
                                      title=f"{env}: {spec.title}", reference=1.0))
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tdil_jax.report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("table_dir", help="runs/paper/<table>, as written by launch/paper.sh")
    p.add_argument("--table", default=None, help=f"layout ({', '.join(TABLES)}; default: the directory's name)")
    args = p.parse_args(argv)
    if args.table is not None and args.table not in TABLES:
        print(f"error: unknown table {args.table!r}; tables: {', '.join(TABLES)}", file=sys.stderr)
        return 2
    try:
        text = render(args.table_dir, args.table)
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.table_dir) / "table.md"
    out.write_text(text)
    pngs = plot(args.table_dir, args.table)
    print(text)
    print(f"wrote {out} and {', '.join(str(p) for p in pngs)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
