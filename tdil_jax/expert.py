"""Train a SAC expert on the ground-truth reward and collect deterministic demos.

    python -m tdil_jax.expert --env hopper                  # train, evaluate
    python -m tdil_jax.expert --env hopper --collect 3      # ... and write 3 demo episodes
    python -m tdil_jax.expert --resume runs/hopper-expert-seed0 --collect 3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np

from tdil_jax.run import cli, loop, results
from tdil_jax import demos
from tdil_jax.envs import env_kwargs
from tdil_jax.agent.rollout import collect_episodes
from tdil_jax.run.rundir import RunDir, package_versions, xla_flags
from tdil_jax.agent.trainer import make_sac_trainer


def collect_demos(trainer, actor_params, num: int, seed: int) -> list[dict]:
    """`num` deterministic episodes with distinct reset keys (independent of training keys)."""
    cfg = trainer.cfg
    root = jax.random.fold_in(jax.random.PRNGKey(seed), 0xDE30)
    keys = [jax.random.fold_in(root, i) for i in range(num)]
    return collect_episodes(trainer.env, trainer.sac.act_deterministic, actor_params, keys,
                            cfg.episode_length)


def save_demo(path: Path, episodes: list[dict], meta: dict, prog: str) -> None:
    """Writes the demo (atomically, `demos.save`) and says where, with each episode's return."""
    npz, _ = demos.save(path, episodes, meta)
    rets = [float(np.sum(e["reward"])) for e in episodes]
    print(f"{prog}: wrote {len(episodes)} demo episodes to {npz} (returns "
          f"{', '.join(f'{r:.1f}' for r in rets)})", file=sys.stderr)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tdil_jax.expert", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_config_args(p)
    p.add_argument("--collect", type=int, default=0, metavar="K", help="write K demo episodes at the end")
    p.add_argument("--demo-out", default=None, help="demo path (default: <out>/demo_<env>.npz)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    args = p.parse_args(argv)
    return cli.main_guard(lambda: _main(args), args.debug)


def _main(args) -> int:
    if args.resume:
        cli.refuse_config_flags_with_resume(args)
        rd = RunDir(args.resume)
        cfg, out = rd.config(args.steps, expect_algo=("sac-expert",)), rd.path
    else:
        cfg = cli.config_from_args(args)
        out = Path(args.out or f"runs/{cfg.env}-expert-seed{cfg.seed}")
    if args.collect < 0:
        raise cli.UsageError("--collect must be >= 0")
    deadline_s = cli.time_limit(args)
    trainer = make_sac_trainer(cfg)  # builds the env: a missing optional one is refused here
    cli.check_writable(out)
    if not args.resume:
        cli.print_cpu_preset_note(args, cfg)
    print(f"expert: SAC on {cfg.env}, {cfg.total_env_steps:,} env steps, {cfg.num_envs} envs, "
          f"{cfg.updates_per_iteration} updates/iteration -> {out}", file=sys.stderr)
    res = loop.run(trainer, out, resume=bool(args.resume), quiet=args.quiet,
                   run_info={"algo": "sac-expert", "env_kwargs": env_kwargs(cfg.env)}, deadline_s=deadline_s)
    devs = jax.local_devices()
    rep = results.report({"env": cfg.env, "algo": "sac-expert", "demo_return": None, "env_steps": int(res.state.env_steps),
                          "wall_clock_s": res.wall_clock_s, "compile_s": res.compile_s,
                          "device_kind": str(devs[0].device_kind), "preset": cfg.preset, "config": cfg.to_dict()},
                         [{"run": None, "seed": cfg.seed, "value": None}], [res.selection], None)
    RunDir(out).write_report(rep)
    (sel,) = rep["runs"]
    summary = {"env_steps": rep["env_steps"], "final_eval_return": sel["final_return"],
               "best_eval_return": sel["oracle_return"], "best_env_steps": sel["oracle_env_steps"],
               "device": rep["device_kind"]}
    if "final_success_rate" in sel:  # envs with a success signal (door)
        summary.update(final_eval_success_rate=sel["final_success_rate"],
                       best_eval_success_rate=sel["oracle_success_rate"])
    succ = ("" if "final_eval_success_rate" not in summary
            else f", success rate {summary['final_eval_success_rate']:.2f}")
    print(f"expert: final eval return {summary['final_eval_return']:.1f}{succ} after "
          f"{summary['env_steps']:,} env steps ({res.wall_clock_s:.0f} s)", file=sys.stderr)
    if args.collect:
        # the demo comes from the best-evaluated policy of the run, not necessarily the last
        params = RunDir(out).selected("oracle", trainer.selected(res.state))[0]["actor"]
        episodes = collect_demos(trainer, params, args.collect, cfg.seed)
        meta = {"env": cfg.env, "env_kwargs": env_kwargs(cfg.env), "episode_length": cfg.episode_length,
                "expert_algo": "sac (tdil_jax.expert)", "expert_env_steps": summary["best_env_steps"],
                "expert_eval_return": summary["best_eval_return"],
                **({"expert_eval_success_rate": summary["best_eval_success_rate"]}
                   if "best_eval_success_rate" in summary else {}),
                "expert_wall_clock_s": res.wall_clock_s, "device": summary["device"],
                "config": cfg.to_dict(), "versions": package_versions(), "xla_flags": xla_flags()}
        save_demo(Path(args.demo_out or out / f"demo_{cfg.env}.npz"), episodes, meta, "expert")
    return 0


if __name__ == "__main__":
    sys.exit(main())
