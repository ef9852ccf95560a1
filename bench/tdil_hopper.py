"""TDIL on MJX hopper on one card: reward-path timings, then a learning run against the clock.

Part 1 (--paths): for each reward path, the median time of one train_chunk at the run's
settings (ms per gradient update) and of the reward computation alone (2 batches x N expert
states, as in one update), so the reward's share of an update is measured, not guessed.
Part 2: a tdil+bc run on the shipped demo (or --demo) until --budget-s of wall clock,
compile included, recording eval return / demo return over env steps and wall clock.

    python bench/tdil_hopper.py --out $OUT --reward-path split_bf16 --budget-s 420
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.agent import rewards  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.agent.tdil import make_tdil_trainer  # noqa: E402
from tdil_jax.train import run_tdil  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from perf import _mlp_flops, median_s as _median_time  # noqa: E402


def time_paths(cfg, env, demo, paths, reps=5):
    """ms per update of a whole chunk, and ms of the reward alone, for each reward path."""
    out = {}
    for path in paths:
        c = dataclasses.replace(cfg, reward_path=path)
        tr = make_tdil_trainer(c, demo, env)
        state = tr.prefill(tr.init(jax.random.PRNGKey(0)))
        t0 = time.perf_counter()
        state, _ = tr.train_chunk(state)
        jax.block_until_ready(state)
        compile_s = time.perf_counter() - t0
        holder = {"s": state}

        def chunk():
            holder["s"], m = tr.train_chunk(holder["s"])
            return m
        chunk_s = _median_time(chunk, reps)
        updates = c.iterations_per_chunk * c.updates_per_iteration
        t = holder["s"].extra
        key = jax.random.PRNGKey(1)
        xs = jax.random.normal(key, (2 * c.batch_size, demo.obs_size)) + np.asarray(demo.obs).mean(0)
        from tdil_jax.agent.networks import PairDiscriminator
        net = PairDiscriminator(tuple(c.disc_hidden_sizes))
        rfn = jax.jit(lambda p, x, e: rewards.tdil_reward(net.apply, p, x, e, path))
        jax.block_until_ready(rfn(t.disc_target_params, xs, t.expert.next_obs))
        reward_s = _median_time(lambda: rfn(t.disc_target_params, xs, t.expert.next_obs), 20)
        n_exp = int(t.expert.next_obs.shape[0])
        flops = 2 * c.batch_size * n_exp * _mlp_flops(demo.obs_size * 2, c.disc_hidden_sizes)
        out[path] = {"ms_per_update": 1e3 * chunk_s / updates, "reward_ms_per_update": 1e3 * reward_s,
                     "reward_share": reward_s / (chunk_s / updates),
                     "reward_tflops": flops / reward_s / 1e12,
                     "env_steps_per_s": c.chunk_env_steps / chunk_s, "compile_s": compile_s}
        print(f"path {path}: {out[path]}", flush=True)
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--env", default="hopper")
    p.add_argument("--demo", default="")
    p.add_argument("--reward-path", default="split_bf16")
    p.add_argument("--budget-s", type=float, default=540)
    p.add_argument("--steps", type=int, default=3_000_000)
    p.add_argument("--paths", default="faithful,split,split_bf16", help="reward paths to time ('' skips)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--run-dir", default="/tmp/tdil_run")
    args = p.parse_args()
    overrides = dict(kv.split("=", 1) for kv in args.set)
    cfg = make_config(args.env, {"total_env_steps": args.steps, "reward_path": args.reward_path,
                                 "demo": args.demo, **overrides})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rec = {"card": jax.devices()[0].device_kind, "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions(), "config": cfg.to_dict()}
    env, demo = load_for(cfg)
    rec["demo_return"] = float(np.mean(demo.episode_return))
    path_json = out / f"tdil_{args.env}.json"
    if args.paths:
        t0 = time.time()
        rec["paths"] = time_paths(cfg, env, demo, args.paths.split(","))
        rec["paths_wall_s"] = time.time() - t0
        write_json(path_json, rec)
    res, summary = run_tdil(cfg, args.run_dir, quiet=True, deadline_s=args.budget_s,
                            env_and_demo=(env, demo))
    curve = [[h["env_steps"], h["time_s"], h["eval/return"], h.get("eval/relative_reward")]
             for h in res.history]
    reach = next((c for c in curve if c[2] >= 0.9 * rec["demo_return"]), None)
    rec["run"] = {"summary": summary, "curve_env_steps_time_return_rel": curve,
                  "reached_90pct": None if reach is None else {"env_steps": reach[0], "wall_clock_s": reach[1]},
                  "first_chunk_s_incl_compile": res.compile_s}
    write_json(path_json, rec)
    import shutil
    for name in ("metrics.jsonl", "learning_curve.png"):
        if (Path(args.run_dir) / name).exists():
            shutil.copy(Path(args.run_dir) / name, out / f"tdil_{args.env}_{name}")
    print("\n| path | ms/update | reward ms/update | reward share | reward TFLOP/s | env-steps/s |")
    print("|---|---|---|---|---|---|")
    for k, v in rec.get("paths", {}).items():
        print(f"| {k} | {v['ms_per_update']:.3f} | {v['reward_ms_per_update']:.3f} | {v['reward_share']:.2f} | "
              f"{v['reward_tflops']:.1f} | {v['env_steps_per_s']:.0f} |")
    print(f"demo return {rec['demo_return']:.1f}; run: {summary['env_steps']} env steps, "
          f"{summary['wall_clock_s']:.0f} s; last {summary['last_return']}, best {summary['oracle_return']}; "
          f"90% reached: {rec['run']['reached_90pct']}")


if __name__ == "__main__":
    main()
