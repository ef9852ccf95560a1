"""Train TDIL (or a baseline: --algo bc | gail | pwil) from one expert demonstration.

    python -m tdil_jax.train --env hopper                      # tdil+bc from the shipped demo
    python -m tdil_jax.train --env hopper --variant tdil+irl   # beta = 0.9, no BC
    python -m tdil_jax.train --env hopper --demo my_demo.npz --num-demos 2 --alpha 0.9
    python -m tdil_jax.train --env hopper --algo pwil          # a baseline, same trainer

Writes under --out: metrics.jsonl / metrics.csv / tb/, learning_curve.png, a policy
checkpoint at each evaluation (policies/), full-state checkpoints (checkpoints/),
config.json and report.json (tdil_jax.run.rundir). `--seeds N` / `--sweep FIELD=...` train N
seeds (x the values) in one program, through the same flow (tdil_jax.run.sweep.train);
`--resume` continues either kind of run directory.
"""

from __future__ import annotations

import argparse
import sys


from tdil_jax.config import algorithms
from tdil_jax.run import cli, sweep


def run_tdil(cfg, out, *, quiet=False, resume=False, deadline_s=None, env_and_demo=None):
    """One run of `cfg.algo` (any registered algorithm), trained and reported: (RunResult,
    report dict), the report being report.json (tdil_jax.run.results.report)."""
    return sweep.train(cfg, out, quiet=quiet, resume=resume, deadline_s=deadline_s, env_and_demo=env_and_demo)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tdil_jax.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_config_args(p)
    p.add_argument("--algo", default=None, help=" | ".join(algorithms.names()) + " (default: the first)")
    p.add_argument("--variant", default=None, help="the algorithm's variant (the first is the default): " + "; ".join(
        f"{a.name}: {' | '.join(a.variants)}" for a in map(algorithms.get, algorithms.names()) if a.variants))
    p.add_argument("--demo", default=None, help="demo .npz (default: the one shipped for --env)")
    p.add_argument("--num-demos", type=int, default=None, help="expert episodes to use (1-3)")
    p.add_argument("--alpha", type=float, default=None, help="positive-sample weight alpha in (0, 1)")
    p.add_argument("--beta", type=float, default=None, help="GAIL reward weight beta in [0, 1]")
    p.add_argument("--no-hard-negatives", action="store_true", help="drop reversed-pair negatives")
    p.add_argument("--reward-path", default=None, help="faithful | split | split_bf16")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its last checkpoint (--steps may raise the total)")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="train seeds S..S+N-1 (S = --seed) in one program, batched over a run axis; "
                        "run i starts exactly as the single run --seed S+i")
    p.add_argument("--sweep", default=None, metavar="FIELD=V1,V2,...",
                   help="also sweep one dynamic setting in the same program, e.g. beta=0,0.1,0.5 "
                        "(runs = seeds x values; static fields: see launch/static_sweep.sh)")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first (multi-process / SLURM launches)")
    args = p.parse_args(argv)
    return cli.main_guard(lambda: _main(args), args.debug)


def _overrides(args) -> dict:
    """Config overrides named by the algorithm flags (--variant: only with an algorithm that has one)."""
    if args.variant is not None and args.algo in algorithms.names() and not algorithms.get(args.algo).variants:
        owner = algorithms.by_method(args.variant)
        whose = f"is a {owner.name.upper()} variant" if owner else f"names no variant (--algo {args.algo} has none)"
        raise cli.UsageError(f"--variant {args.variant} {whose}; drop it or drop --algo {args.algo}")
    extra = {"algo": args.algo, "variant": args.variant, "demo": args.demo, "num_demos": args.num_demos,
             "alpha_pos": args.alpha, "beta": args.beta, "reward_path": args.reward_path}
    if args.no_hard_negatives:
        extra["hard_negatives"] = False
    return extra


def _main(args) -> int:
    """One flow for one run and for a --seeds/--sweep program (R = 1 is the single-run layout):
    the arguments as a job (cli.train_job), the job trained and reported (sweep.train)."""
    job = cli.train_job(args, _overrides(args))
    _, rep = sweep.train(job.cfg, job.out, seeds=job.seeds, sweep=job.sweep, quiet=args.quiet, resume=job.resume,
                         env_and_demo=job.env_and_demo, deadline_s=job.deadline_s)
    if job.seeds is not None:
        print(f"normalised returns (by the demo's return {rep['demo_return']:.1f}), mean ± std over seeds:\n"
              f"{rep['table_text']}", file=sys.stderr)
        return 0
    (r,) = rep["runs"]
    fmt = {k: "n/a" if r[f"{k}_return"] is None else f"{r[f'{k}_return']:.1f}" for k in ("final", "oracle", "blind")}
    print(f"tdil: last return {fmt['final']}, oracle {fmt['oracle']}, blind {fmt['blind']} (demo "
          f"{rep['demo_return']:.1f}) after {rep['env_steps']:,} env steps, {rep['wall_clock_s']:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
