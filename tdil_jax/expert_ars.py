"""Train a linear ARS expert on the ground-truth reward and collect deterministic demos
(tdil_jax.experts.ars; the SAC expert is `python -m tdil_jax.expert`).

    python -m tdil_jax.expert_ars --env ant --time-limit 3600 --collect 3
    python -m tdil_jax.expert_ars --resume runs/ant-ars-seed0 --iterations 600 --collect 3
    python -m tdil_jax.expert_ars --fork runs/ant-ars-seed0 --set step_size=0.0075 --out runs/ant-fine

`--fork` starts a new run from another run's latest checkpoint with changed settings: it
carries the parent's state, metrics and wall clock, and config.json names the parent.

Every `eval_every` iterations the policy is evaluated, checkpointed and logged; the demo comes
from the best-evaluated policy, rolled out in the same MJX env the product trains in.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import jax
import numpy as np

from tdil_jax.run import cli
from tdil_jax.run.deadline import Deadline
from tdil_jax.experts.ars import ARS, ARS_PRESETS, ARSConfig, act
from tdil_jax.envs import env_kwargs, make_env
from tdil_jax.expert import save_demo
from tdil_jax.io.logger import MetricsLogger, Progress
from tdil_jax.io.plots import plot_curves
from tdil_jax.agent.rollout import collect_episodes
from tdil_jax.run.results import REPORT_VERSION
from tdil_jax.run.rundir import RunDir, package_versions, xla_flags
from tdil_jax.config.validation import ConfigError

ALGO = "ars-expert"
_BOOLS = {"true": True, "1": True, "false": False, "0": False}
_KIND_NAMES = {int: "an integer", float: "a number", bool: "true or false"}


# fields a fork keeps: the env, the evaluation keys and the policy's input (the weights' shape)
_FORK_FIXED = ("env", "seed", "phase_harmonics", "phase_period")


def make_config(env: str, seed: int = 0, sets: list[str] = (), iterations: int | None = None) -> ARSConfig:
    """The env's ARS preset with `FIELD=VALUE` overrides."""
    if env not in ARS_PRESETS:
        raise ConfigError(f"ARS has no preset for env {env!r} (presets: {', '.join(ARS_PRESETS)}); "
                          f"pass every setting with --set or use `python -m tdil_jax.expert`")
    return _apply_sets({**ARS_PRESETS[env], "env": env, "seed": seed}, sets, iterations, ("env", "seed"))


def _apply_sets(values: dict, sets, iterations: int | None, fixed: tuple[str, ...]) -> ARSConfig:
    values = dict(values)
    fields = {f.name: f.type for f in ARSConfig.__dataclass_fields__.values()}
    for item in sets:
        name, sep, raw = item.partition("=")
        if not sep or name not in fields or name in fixed:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of "
                              f"{', '.join(f for f in fields if f not in fixed)}")
        kind = {"int": int, "bool": bool}.get(str(fields[name]), float)
        try:
            values[name] = _BOOLS[raw.lower()] if kind is bool else kind(raw)
        except (KeyError, ValueError):
            raise ConfigError(f"--set {item!r}: {raw!r} is not {_KIND_NAMES[kind]}") from None
    if iterations is not None:
        values["iterations"] = iterations
    return ARSConfig(**values)


def collect_demos(env, params, cfg: ARSConfig, num: int) -> list[dict]:
    """`num` deterministic episodes; reset keys as the SAC expert's (`tdil_jax.expert`)."""
    root = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0xDE30)
    keys = [jax.random.fold_in(root, i) for i in range(num)]
    return collect_episodes(env, act, params, keys, cfg.episode_length, timed=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tdil_jax.expert_ars", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="ant", help=f"environment with an ARS preset ({', '.join(ARS_PRESETS)})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=None, help="total ARS iterations (default: the config's)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one ARSConfig field, e.g. --set num_directions=120 (repeatable)")
    p.add_argument("--out", default=None, help="run directory (default: runs/<env>-ars-seed<seed>)")
    cli.add_time_limit_arg(p, "iteration")
    p.add_argument("--collect", type=int, default=0, metavar="K", help="write K demo episodes at the end")
    p.add_argument("--demo-out", default=None, help="demo path (default: <out>/demo_<env>.npz)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    p.add_argument("--fork", default=None, metavar="RUN_DIR",
                   help="start a run in --out from RUN_DIR's latest checkpoint, with its config and --set changes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    args = p.parse_args(argv)
    return cli.main_guard(lambda: _main(args, argv), args.debug)


def _saved_config(run: Path, flag: str) -> dict:
    """The config values of the ARS run in `run`."""
    rd = RunDir(run)
    saved = rd.saved(flag, kind="an ARS run directory")
    if saved.get("algo") != ALGO:
        raise cli.UsageError(f"{flag} {str(run)!r}: made by {saved.get('algo')!r}, not by this command")
    return dict(saved["config"])


def _wall_clock(run: Path, iteration: int) -> float:
    """Seconds the run had spent when it reached `iteration`: that row's `time_s` (a session that
    was killed wrote no report), else the report's total."""
    rd = RunDir(run)
    if any(r.get("iteration") == iteration for r in rd.metrics()):
        return rd.elapsed_at(iteration, key="iteration")
    return float(rd.report().get("wall_clock_s", 0.0)) if rd.has_report() else 0.0


def _main(args, argv) -> int:
    if args.collect < 0:
        raise cli.UsageError("--collect must be >= 0")
    deadline = Deadline(cli.time_limit(args))   # counts this process, as training's does
    parent = Path(args.fork) if args.fork else None
    if args.resume:
        if args.set or args.out or parent:
            raise cli.UsageError("--resume continues a run with its own config: drop --set / --out / --fork")
        out = Path(args.resume)
        cfg = _apply_sets(_saved_config(out, "--resume"), (), args.iterations, ())
    else:
        if parent:
            if not args.out:
                raise cli.UsageError("--fork needs --out: the new run's directory")
            parent_values = _saved_config(parent, "--fork")
            cfg = _apply_sets(parent_values, args.set, args.iterations, _FORK_FIXED)
        else:
            cfg = make_config(args.env, args.seed, args.set, args.iterations)
        out = Path(args.out or f"runs/{cfg.env}-ars-seed{cfg.seed}")
        if (out / "checkpoints").exists():
            raise cli.UsageError(f"--out {str(out)!r} already holds a run: --resume it or pick another --out")
    env = make_env(cfg.env)
    train_env = None if not cfg.shapes_training else make_env(
        cfg.env, terminate=cfg.train_terminate,
        ctrl_cost_weight=cfg.train_ctrl_cost if cfg.train_ctrl_cost >= 0 else None)
    obs_size = int(jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs.shape[-1])
    ars = ARS(env, cfg, obs_size, env.action_size, train_env)
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(cfg.seed))
    rd = RunDir(out)
    ckpt = rd.checkpointer(keep=2)
    state = ars.init(k_train)
    done_s = 0.0
    header = {"algo": ALGO, "command": " ".join(["python -m tdil_jax.expert_ars", *(argv or sys.argv[1:])])}
    if args.resume:
        state = ckpt.restore(None, state)
        done_s = _wall_clock(out, int(state.iteration))
    elif parent:
        source = RunDir(parent).checkpointer(keep=2)
        state = source.restore(None, state)
        source.close()
        done_s = _wall_clock(parent, int(state.iteration))
        out.mkdir(parents=True, exist_ok=True)
        for name in ("metrics.jsonl", "metrics.csv"):  # the lineage's curve; the logger drops rows past it0
            if (parent / name).is_file():
                shutil.copyfile(parent / name, out / name)
        ckpt.save(int(state.iteration), state)
        rd.write_config(cfg.to_dict(), **header, forked_from={
            "run": str(parent), "iteration": int(state.iteration), "wall_clock_s": done_s,
            "config": parent_values})
    else:
        rd.write_config(cfg.to_dict(), **header)
    it0 = int(state.iteration)
    print(f"expert_ars: ARS on {cfg.env}, iterations {it0} -> {cfg.iterations}, {2 * cfg.num_directions} "
          f"episodes of {cfg.episode_length} steps each -> {out}", file=sys.stderr)
    logger = MetricsLogger(out, keep_until=it0 if args.resume or parent else None)
    progress = Progress(cfg.iterations, desc=f"ars {cfg.env}", quiet=args.quiet)
    progress.update(it0)
    t0 = time.time()
    row = {}
    try:
        while int(state.iteration) < cfg.iterations:
            deadline.start()
            state, m = ars.step(state)
            it = int(state.iteration)
            row = {k: float(v) for k, v in jax.device_get(m).items()}
            if not np.all(np.isfinite(np.asarray(state.weights))):
                raise FloatingPointError(f"ARS weights became non-finite at iteration {it}; lower "
                                         f"--set step_size (now {cfg.step_size}) and start again")
            out_of_time = deadline.out_of_time()
            if it % cfg.eval_every == 0 or it == cfg.iterations or out_of_time:
                state, e = ars.evaluate(state, jax.random.fold_in(k_eval, it))
                row.update({k: float(v) for k, v in jax.device_get(e).items()})
                ckpt.save(it, state)
            row.update(iteration=it, env_steps=float(state.env_steps), time_s=done_s + time.time() - t0)
            logger.write(it, row)
            progress.update(it, ret=row["train/return"], **({"eval": row["eval/return"]} if "eval/return" in row else {}))
            if out_of_time:
                break
            deadline.done()
    finally:
        progress.close()
        logger.close()
    wall = done_s + time.time() - t0
    summary = {"env": cfg.env, "algo": ALGO, "iterations": int(state.iteration),
               "env_steps": float(state.env_steps), "wall_clock_s": wall,
               "best_eval_return": float(state.best_return), "final_eval_return": row.get("eval/return"),
               "device": str(jax.devices()[0].device_kind), "config": cfg.to_dict(),
               "runs": [{"run": None, "seed": cfg.seed, "final_return": row.get("eval/return"),
                         "oracle_return": float(state.best_return)}]}
    rd.write_report({"report_version": REPORT_VERSION, **summary})
    plot_curves(rd.metrics(), out / "learning_curve.png",
                ys=("eval/return", "train/return"), title=f"ARS expert, {cfg.env}")
    print(f"expert_ars: best eval return {summary['best_eval_return']:.1f} after {int(state.iteration)} "
          f"iterations, {summary['env_steps']:,.0f} env steps ({wall:.0f} s)", file=sys.stderr)
    if args.collect:
        params = ars.params(state.best_weights, state.best_stats)
        episodes = collect_demos(env, params, cfg, args.collect)
        meta = {"env": cfg.env, "env_kwargs": env_kwargs(cfg.env), "episode_length": cfg.episode_length,
                "expert_algo": "ARS V2-t linear policy (tdil_jax.expert_ars), the best-evaluated one",
                "expert_env_steps": summary["env_steps"], "expert_eval_return": summary["best_eval_return"],
                "expert_wall_clock_s": wall, "device": summary["device"], "config": cfg.to_dict(),
                "versions": package_versions(), "xla_flags": xla_flags()}
        save_demo(Path(args.demo_out or out / f"demo_{cfg.env}.npz"), episodes, meta, "expert_ars")
    return 0


if __name__ == "__main__":
    sys.exit(main())
