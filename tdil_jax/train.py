"""Train TDIL (or a baseline: --algo bc | gail | pwil) from one expert demonstration.

    python -m tdil_jax.train --env hopper                      # tdil+bc from the shipped demo
    python -m tdil_jax.train --env hopper --variant tdil+irl   # beta = 0.9, no BC
    python -m tdil_jax.train --env hopper --demo my_demo.npz --num-demos 2 --alpha 0.9
    python -m tdil_jax.train --env hopper --algo pwil          # a baseline, same trainer

Writes under --out: metrics.jsonl / metrics.csv / tb/, learning_curve.png, a policy
checkpoint at each evaluation (policies/), full-state checkpoints (checkpoints/),
config.json and summary.json. `--seeds N` / `--sweep FIELD=...` train N seeds (x the values)
in one program (tdil_jax.run.sweep); `--resume` continues either kind of run directory.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

from tdil_jax.config import algorithms
from tdil_jax.run import cli, cpu_note, loop, results
from tdil_jax import demos
from tdil_jax.io import write_json
from tdil_jax.run.metrics import robust_panel


def resumable() -> tuple[str, ...]:
    """The recorded `algo` of the runs this command may resume: every resumable algorithm's methods."""
    return tuple(m for a in map(algorithms.get, algorithms.names()) if a.resumable for m in a.methods)


def plot_keys(cfg) -> tuple:
    """The learning curve's panels for `cfg`: the normalised return (beside it, under each
    perturbed evaluation protocol), then the algorithm's own."""
    robust = robust_panel(cfg.eval_protocols)
    return ("eval/normalized_return", *([robust] if robust else []), *algorithms.get(cfg.algo).plot_keys)


def cpu_reward_path(cfg, env_and_demo, explicit: dict):
    """Under the CPU preset, TDIL's reward path measured on the spot: split_bf16 only where this
    CPU's bf16 matmuls are faster (tdil_jax.run.cpu_note.faster_reward_path), unless the command
    line chose one; one line says which and why."""
    import dataclasses

    if not cfg.preset.startswith("cpu") or not algorithms.get(cfg.algo).reward_path or "reward_path" in explicit:
        return cfg
    demo = env_and_demo[1]
    path, rates = cpu_note.faster_reward_path(cfg, demo.obs_size, demo.next_obs)
    print(f"note: reward path {path} (measured here: split {rates['split'] / 1e6:.2f}, split_bf16 "
          f"{rates['split_bf16'] / 1e6:.2f} M pairs/s; bf16 is used only where it is >= 10 % faster); "
          f"--reward-path sets it", file=sys.stderr, flush=True)
    return dataclasses.replace(cfg, reward_path=path)


def print_cpu_note(cfg, env_and_demo, cpu_preset: bool = False, resumed: bool = False) -> None:
    """On a machine without an accelerator, one line: how long this run would take here, and
    the flags of a short look (tdil_jax.run.cpu_note)."""
    demo = env_and_demo[1]
    note = cpu_note.cpu_note(cfg, demo.obs_size, demo.action_size, demo.next_obs, cpu_preset=cpu_preset,
                             resumed=resumed)
    if note:
        print(note, file=sys.stderr, flush=True)


def run_tdil(cfg, out, *, quiet=False, resume=False, deadline_s=None, env_and_demo=None):
    """Builds the trainer of `cfg.algo` (any registered algorithm), trains, writes the summary.
    Returns (RunResult, summary dict)."""
    env, demo = env_and_demo or demos.load_for(cfg)
    demo_return = float(np.mean(demo.episode_return))
    res = loop.run(algorithms.make_trainer(cfg, demo, env), out, quiet=quiet, resume=resume, demo_return=demo_return,
                   references={"eval/normalized_return": 1.0}, plot_keys=plot_keys(cfg),
                   progress=algorithms.get(cfg.algo).progress,
                   run_info={"algo": cfg.method, "demo_return": demo_return,
                             "demo": cfg.demo or f"shipped:{cfg.env}"},
                   deadline_s=deadline_s)
    summary = {"env": cfg.env, "algo": cfg.algo, "variant": cfg.method, "demo_return": demo_return,
               "env_steps": int(res.state.env_steps), "wall_clock_s": res.wall_clock_s,
               **results.normalize_summary(results.summary_returns(res.selection), demo_return),
               "device": str(jax.devices()[0].device_kind)}
    summary.update(preset=cfg.preset, config=cfg.to_dict())
    write_json(Path(out) / "summary.json", summary)
    return res, summary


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
    cli.time_limit(args)  # a bad --time-limit is refused before anything is written
    if getattr(args, "distributed", False):
        try:
            jax.distributed.initialize()  # before anything touches a device
        except (ValueError, RuntimeError) as e:
            raise cli.UsageError(f"--distributed: jax.distributed.initialize() failed ({e}); launch "
                                 f"under a cluster manager (see launch/slurm_sweep.sh) or drop --distributed") from None
    if args.resume:
        cli.refuse_config_flags_with_resume(args)
    if args.seeds is not None or args.sweep is not None or (args.resume and _is_sweep(args.resume)):
        return _main_sweep(args)
    extra = _overrides(args)
    if args.resume:
        cfg, out = cli.resume_config(args.resume, args.steps, expect_algo=resumable())
    else:
        cfg = cli.config_from_args(args, extra)
        out = Path(args.out or f"runs/{cfg.env}-{cfg.method}-seed{cfg.seed}")
    env_and_demo = demos.load_for(cfg)  # validate the demo before anything is written or compiled
    cli.check_writable(out)
    if not args.resume:
        cli.print_cpu_preset_note(args, cfg)
        cfg = cpu_reward_path(cfg, env_and_demo, cli.explicit_overrides(args, extra))
    path = f", reward path {cfg.reward_path}" if algorithms.get(cfg.algo).reward_path else ""
    print(f"tdil: {cfg.method} on {cfg.env} ({cfg.preset} config), {cfg.total_env_steps:,} env steps, "
          f"{cfg.num_envs} envs{path} -> {out}", file=sys.stderr)
    print_cpu_note(cfg, env_and_demo, cfg.preset.startswith("cpu"), resumed=bool(args.resume))
    res, s = run_tdil(cfg, out, quiet=args.quiet, resume=bool(args.resume), env_and_demo=env_and_demo,
                      deadline_s=cli.time_limit(args))
    def fmt(v):
        return "n/a" if v is None else f"{v:.1f}"

    print(f"tdil: last return {fmt(s['last_return'])}, oracle {fmt(s['oracle_return'])}, blind "
          f"{fmt(s['blind_return'])} (demo {s['demo_return']:.1f}) after {s['env_steps']:,} env steps, "
          f"{s['wall_clock_s']:.0f} s", file=sys.stderr)
    return 0


def _is_sweep(run_dir: str) -> bool:
    """Whether `run_dir` holds a --seeds/--sweep program (its config.json lists its runs)."""
    try:
        return "runs" in json.loads((Path(run_dir) / "config.json").read_text())
    except (OSError, ValueError, TypeError):
        return False  # resume_config says what is wrong with it


def _main_sweep(args) -> int:
    """--seeds / --sweep: seeds x values runs in one program (tdil_jax.run.sweep.run_sweep); with
    --resume, such a program continued from its last checkpoint."""
    from tdil_jax.run import sweep, sweep_spec

    if args.resume:
        cfg, out = cli.resume_config(args.resume, args.steps, expect_algo=resumable())
        seeds, parsed = sweep_spec.saved_sweep(json.loads((out / "config.json").read_text()))
    else:
        seeds = 1 if args.seeds is None else args.seeds
        if seeds < 1:
            raise cli.UsageError(f"--seeds {seeds}: must be at least 1")
        cfg = cli.config_from_args(args, _overrides(args))
        parsed = None if args.sweep is None else sweep_spec.parse_sweep(args.sweep)  # refuse before compiling
    if parsed is not None:
        cfg = sweep_spec.sweep_config(cfg, *parsed)
    tag = "" if parsed is None else f"-{parsed[0]}"
    if not args.resume:
        out = Path(args.out or f"runs/{cfg.env}-{cfg.method}-seeds{seeds}{tag}")
    env_and_demo = demos.load_for(cfg)
    cli.check_writable(out)
    if not args.resume:
        cli.print_cpu_preset_note(args, cfg)
        cfg = cpu_reward_path(cfg, env_and_demo, cli.explicit_overrides(args, _overrides(args)))
    n_runs = seeds * (1 if parsed is None else len(parsed[1]))
    values = "" if parsed is None else f" x {parsed[0]}=" + ",".join(results.format_value(v) for v in parsed[1])
    print(f"tdil: {cfg.method} on {cfg.env} ({cfg.preset} config), {n_runs} runs ({seeds} seeds{values}) in one "
          f"program, {cfg.total_env_steps:,} env steps each -> {out}", file=sys.stderr)
    print_cpu_note(cfg, env_and_demo, cfg.preset.startswith("cpu"), resumed=bool(args.resume))
    sweep.run_sweep(cfg, out, seeds=seeds, sweep=parsed, quiet=args.quiet, env_and_demo=env_and_demo,
                    resume=bool(args.resume), deadline_s=cli.time_limit(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
