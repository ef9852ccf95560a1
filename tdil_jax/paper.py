"""The paper's tables as training programs (`launch/paper.sh` runs this module).

    python -m tdil_jax.paper main hopper walker2d            # Table 2's TDIL columns
    python -m tdil_jax.paper all hopper --fast --dry-run     # print every table's commands
    python -m tdil_jax.paper ablation hopper -- --set reward_path=split

Each table is a set of programs, one `python -m tdil_jax.train --seeds N` each (the seeds
in one vmapped program; a dynamic setting such as alpha or beta swept inside it), and the
columns `tdil_jax.report` renders from them. Program `name` of table `T` on env `E` writes
OUT/T/E/name/. A program identical to one finished (or planned) for another table is
linked there instead of run twice: `tdil+bc` is in four tables. Defaults: 5 seeds, 3M env
steps, the authors' setting (`--config reference`); `--fast` uses the env's fast preset.
Arguments after `--` go to every train command. See docs/FIDELITY.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

ALPHAS = (0.5, 0.67, 0.9, 0.99)
BETAS = (0.0, 0.1, 0.2, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0)


@dataclasses.dataclass(frozen=True)
class Program:
    name: str                  # run directory under OUT/<table>/<env>/
    flags: tuple[str, ...]     # train flags that define it


@dataclasses.dataclass(frozen=True)
class Column:
    program: str               # Program.name
    value: Optional[float]     # the swept value (None: the program has no sweep)
    header: str


@dataclasses.dataclass(frozen=True)
class Table:
    title: str
    programs: tuple[Program, ...]
    columns: tuple[Column, ...]
    kind: str = "returns"      # returns | alpha (+ TD accuracies) | demos (demo return per cell) | blind
    demo_column: bool = False  # a last column with the demo's raw return (the paper's "Expert")


def _sweep(field: str, values) -> tuple[str, ...]:
    return ("--sweep", f"{field}=" + ",".join(f"{v:g}" for v in values))


TDIL_BC = Program("tdil+bc", ("--variant", "tdil+bc"))
TDIL_IRL = Program("tdil+irl", ("--variant", "tdil+irl", "--num-demos", "1"))
BC_COL = Column("tdil+bc", None, "Ours (R_TDIL + BC)")

TABLES: dict[str, Table] = {
    "main": Table("Table 2, TDIL columns: normalised return, oracle selection",
                  (TDIL_BC, TDIL_IRL), (BC_COL, Column("tdil+irl", None, "Ours (R_agg, β = 0.9)")),
                  demo_column=True),
    "ablation": Table("Ablation: TDIL with and without the BC loss and the hard negatives",
                      (TDIL_BC, Program("no_bc", ("--variant", "tdil")),
                       Program("no_hard", ("--variant", "tdil+bc", "--no-hard-negatives"))),
                      (Column("tdil+bc", None, "R_TDIL + BC"), Column("no_bc", None, "w/o BC"),
                       Column("no_hard", None, "w/o hard negatives"))),
    "alpha": Table("α: normalised return and transition-discriminator accuracies (TDIL + BC)",
                   (Program("alpha", ("--variant", "tdil+bc", *_sweep("alpha_pos", ALPHAS))),),
                   tuple(Column("alpha", a, f"α = {a:g}") for a in ALPHAS), kind="alpha"),
    "beta": Table("β: normalised return of R_agg = β R_IRL + (1 − β) R_TDIL without BC",
                  (TDIL_BC, Program("beta", ("--variant", "tdil+irl", *_sweep("beta", BETAS)))),
                  (Column("tdil+bc", None, "0 + BC"), *(Column("beta", b, f"{b:g}") for b in BETAS)),
                  demo_column=True),
    "demos": Table("1, 2 and 3 demonstrations (R_agg): normalised return (demo return)",
                   tuple(Program(f"demos{k}", ("--variant", "tdil+irl", "--num-demos", str(k)))
                         for k in (1, 2, 3)),
                   tuple(Column(f"demos{k}", None, f"{k} demo{'s' if k > 1 else ''}") for k in (1, 2, 3)),
                   kind="demos"),
    "blind": Table("Blind model selection (TDIL + BC): normalised returns and decrease ratio",
                   (TDIL_BC,), (BC_COL,), kind="blind"),
}


def program_argv(table: str, env: str, program: Program, *, out_root, seeds: int = 5,
                 steps: int = 3_000_000, fast: bool = False, extra: Sequence[str] = ()) -> list[str]:
    """The `python -m tdil_jax.train` arguments of one program (its --out last)."""
    setting = () if fast else ("--config", "reference")
    out = Path(out_root) / table / env / program.name
    return ["--env", env, "--seeds", str(seeds), "--steps", str(steps), "--quiet", *setting,
            *program.flags, *extra, "--out", str(out)]


def plan(tables: Sequence[str], envs: Sequence[str], **kw) -> list[tuple[str, str, Program, list[str]]]:
    """(table, env, program, train argv) for every program of `tables` on `envs`."""
    return [(t, env, p, program_argv(t, env, p, **kw)) for t in tables for env in envs
            for p in TABLES[t].programs]


def _signature(argv: Sequence[str]) -> list[str]:
    return list(argv[:-2])  # without "--out DIR"


def _finished(run_dir: Path) -> Optional[list[str]]:
    f = run_dir / "paper.json"
    from tdil_jax.run.rundir import RunDir

    if RunDir(run_dir).has_report() and f.is_file():
        return json.loads(f.read_text())["argv"]
    return None


def _train_subprocess(argv: list[str]) -> int:
    return subprocess.call([sys.executable, "-m", "tdil_jax.train", *argv])


def run(tables: Sequence[str], envs: Sequence[str], *, out_root="runs/paper", dry_run: bool = False,
        train: Callable[[list[str]], int] = _train_subprocess, log=print, **kw) -> int:
    """Runs (or with `dry_run` prints) the programs of `tables` on `envs`, one after another.

    A program whose directory already holds its finished run is skipped; one identical to a
    program finished or planned elsewhere under `out_root` is linked to it. Returns the first
    non-zero exit code of a train command, else 0."""
    out_root = Path(out_root)
    done: dict[tuple, Path] = {}
    for run_dir in out_root.glob("*/*/*"):
        sig = _finished(run_dir)
        if sig is not None and not run_dir.is_symlink():
            done.setdefault(tuple(sig), run_dir)
    for table, env, prog, argv in plan(tables, envs, out_root=out_root, **kw):
        out, sig = Path(argv[-1]), tuple(_signature(argv))
        if _finished(out) == list(sig):
            log(f"# done: {out}")
            continue
        if sig in done and done[sig] != out:
            log(f"# same program as {done[sig]}: {out} links to it")
            if not dry_run:
                out.parent.mkdir(parents=True, exist_ok=True)
                out.symlink_to(Path("..", "..", *done[sig].parts[-3:]), target_is_directory=True)
            continue
        log(shlex.join(["python", "-m", "tdil_jax.train", *argv]))
        done[sig] = out
        if dry_run:
            continue
        rc = train(list(argv))
        if rc:
            log(f"# {table}/{env}/{prog.name} failed with exit code {rc}; remove {out} before running it again")
            return rc
        (out / "paper.json").write_text(json.dumps({"table": table, "env": env, "program": prog.name,
                                                    "argv": list(sig)}, indent=1))
    for table in tables:
        log(f"# render: python -m tdil_jax.report {out_root / table}")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    names = ", ".join(TABLES)
    p = argparse.ArgumentParser(prog="launch/paper.sh", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                usage="%(prog)s [options] TABLE ENV... [-- TRAIN ARGS...]")
    p.add_argument("table", help=f"one of {names}, or all")
    p.add_argument("envs", nargs="+", metavar="ENV", help="environments, e.g. hopper walker2d")
    p.add_argument("--fast", action="store_true", help="the env's fast preset instead of --config reference")
    p.add_argument("--seeds", type=int, default=5, help="seeds per program (default 5)")
    p.add_argument("--steps", type=int, default=3_000_000, help="env steps per run (default 3M)")
    p.add_argument("--out", default="runs/paper", help="root directory (default runs/paper)")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = p.parse_args(argv)
    if args.table != "all" and args.table not in TABLES:
        p.error(f"unknown table {args.table!r}; tables: {names}, all")
    if args.seeds < 1 or args.steps < 1:
        p.error("--seeds and --steps must be positive")
    from tdil_jax.envs import KNOWN_ENVS  # names checked before any program starts

    bad = [e for e in args.envs if e not in KNOWN_ENVS]
    if bad:
        p.error(f"unknown environment {bad[0]!r}; known: {', '.join(KNOWN_ENVS)}")
    tables = list(TABLES) if args.table == "all" else [args.table]
    return run(tables, args.envs, out_root=args.out, dry_run=args.dry_run, seeds=args.seeds,
               steps=args.steps, fast=args.fast, extra=extra)


if __name__ == "__main__":
    sys.exit(main())
