"""Measure a TDIL setting on this machine's CPU before a long run (issue #22 item 1).

Times, after compile: one training chunk with relabelling switched off (ms per env step:
env step, insert-time R_TDIL, D step, SAC), and the whole-buffer relabel per 4096-row
block; then projects the wall clock of a run of --steps env steps with relabelling every
`relabel_every` iterations as  steps x per-step + sum over relabels of (blocks filled x
block time). Writes OUT/cpu_setting.json (card, commit, command, config, figures).

    python bench/cpu_setting.py --out bench/results/hopper_cpu           # the --cpu preset
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.agent import rewards as rewards_lib  # noqa: E402
from tdil_jax.config import load_yaml, make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.agent.networks import PairDiscriminator  # noqa: E402
from tdil_jax.agent.tdil import make_tdil_trainer  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from perf import Chunked, median_s  # noqa: E402


def measure(cfg, env, demo, iterations: int, reps: int) -> dict:
    block = 4096
    net = PairDiscriminator(tuple(cfg.disc_hidden_sizes))
    d = demo.obs_size
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, d)), jnp.zeros((1, d)))
    expert = jnp.asarray(demo.next_obs)
    x = jax.random.normal(jax.random.PRNGKey(1), (block, d)) + jnp.asarray(demo.obs).mean(0)
    f = jax.jit(lambda p, x, e: rewards_lib.tdil_reward(net.apply, p, x, e, cfg.reward_path))
    jax.block_until_ready(f(params, x, expert))
    block_s = median_s(lambda: f(params, x, expert), reps)

    c = dataclasses.replace(cfg, relabel_every=10 ** 9 if cfg.relabel_every else 0,
                            chunk_env_steps=cfg.num_envs * iterations, eval_every=cfg.num_envs * iterations,
                            warmup_steps=max(cfg.batch_size, cfg.num_envs))
    tr = make_tdil_trainer(c, demo, env)
    t0 = time.time()
    state = jax.block_until_ready(tr.prefill(tr.init(jax.random.PRNGKey(0))))
    chunk = Chunked(tr.train_chunk, state)
    compile_s = time.time() - t0  # prefill and the first chunk, compiles included
    chunk_s = median_s(chunk, reps)
    per_step = chunk_s / c.chunk_env_steps
    steps = cfg.total_env_steps
    relabel_s = 0.0
    if cfg.relabel_every:
        every = cfg.relabel_every * cfg.num_envs  # env steps between relabels
        for at in range(cfg.warmup_steps, steps, every):
            relabel_s += block_s * -(-min(at, cfg.buffer_size) // block)
    return {"compile_s": compile_s, "chunk_s": chunk_s, "env_steps_per_s_without_relabel": 1 / per_step,
            "ms_per_update_without_relabel": 1e3 * chunk_s / (iterations * c.updates_per_iteration),
            "relabel_block_s": block_s, "relabel_rows_per_s": block / block_s,
            "projected_relabel_s": relabel_s, "projected_train_s": steps * per_step,
            "projected_total_s": steps * per_step + relabel_s,
            "env_steps_per_s_with_relabel": steps / (steps * per_step + relabel_s)}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="", help="YAML overrides over the --cpu preset")
    p.add_argument("--env", default="hopper")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--iterations", type=int, default=250)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--out", default="")
    args = p.parse_args()
    cfg = make_config(args.env, {**(load_yaml(args.config) if args.config else {}),
                                 **dict(kv.split("=", 1) for kv in args.set)}, cpu=True)
    env, demo = load_for(cfg)
    rec = {"card": f"cpu ({os.cpu_count()} cores)", "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions(), "config": cfg.to_dict(),
           "load_average_at_start": os.getloadavg()}
    rec["figures"] = measure(cfg, env, demo, args.iterations, args.reps)
    rec["load_average_at_end"] = os.getloadavg()
    print({k: round(v, 3) for k, v in rec["figures"].items()})
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        write_json(Path(args.out) / "cpu_setting.json", rec)


if __name__ == "__main__":
    main()
