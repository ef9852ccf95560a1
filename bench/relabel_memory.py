"""Peak memory and speed of the amortised relabel against its block size (rows per block).

For each block size: XLA's own accounting of the compiled training chunk's temporary memory
(`memory_analysis().temp_size_in_bytes`, the peak a run needs beside its state; no run
needed, so not disturbed by other jobs) for 1 and 2 runs in one program, and the median wall
time of one relabel of a full buffer (`--time-rows`) plus the demo, the block sizes interleaved so a shared
machine's load falls on all alike. `default` is tdil_jax.agent.tdil.TDIL.relabel_block (RELABEL_PAIRS
pairs per block); 4096 rows was the fixed block before. Writes OUT/relabel_memory.json.

    python bench/relabel_memory.py --out bench/results/relabel_memory            # hopper, --cpu
    python bench/relabel_memory.py --out $OUT --gpu-preset --blocks default,4096  # GPU sizes
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.run.batching import make_batched, run_keys  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.agent.tdil import RELABEL_PAIRS, TDIL, make_tdil_trainer  # noqa: E402


def chunk_temp_gib(cfg, env, demo, block: int, runs: int) -> float:
    """Temporary memory of the compiled `runs`-run training chunk with relabel blocks of `block`."""
    tdil_relabel = TDIL.relabel

    def relabel(self, t, buf, hp=None, block_=None):
        return tdil_relabel(self, t, buf, hp, block)

    TDIL.relabel = relabel
    try:
        bt = make_batched(make_tdil_trainer(cfg, demo, env), runs)
        shapes = jax.eval_shape(lambda: bt.prefill(bt.init(run_keys(0, runs))))
        return bt.train_chunk.lower(shapes).compile().memory_analysis().temp_size_in_bytes / 2 ** 30
    finally:
        TDIL.relabel = tdil_relabel


def relabel_timer(cfg, env, demo, block: int, rows: int):
    """A function timing one relabel of a full `rows`-row buffer (random states near the demo's)."""
    tr = make_tdil_trainer(dataclasses.replace(cfg, buffer_size=rows), demo, env)
    tdil = TDIL(cfg, tr.sac.obs_size, tr.sac.action_size)
    s = tr.init(jax.random.PRNGKey(0))
    cap = s.buffer.data.next_obs.shape[0]
    noise = jax.random.normal(jax.random.PRNGKey(1), s.buffer.data.next_obs.shape)
    buf = s.buffer.replace(size=jnp.int32(cap), data=s.buffer.data.replace(
        next_obs=noise * 0.1 + jnp.asarray(demo.next_obs).mean(0)))
    f = jax.jit(lambda t, b: tdil.relabel(t, b, block=block)[1].data.reward)
    jax.block_until_ready(f(s.extra, buf))

    def once() -> float:
        t0 = time.perf_counter()
        jax.block_until_ready(f(s.extra, buf))
        return time.perf_counter() - t0

    return once, f(s.extra, buf)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--env", default="hopper")
    p.add_argument("--gpu-preset", action="store_true", help="the env's GPU preset (default: --cpu)")
    p.add_argument("--blocks", default="default,1024,4096", help="rows per block; 'default' = relabel_block")
    p.add_argument("--runs", default="1,2", help="runs per program for the memory figure")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--time-rows", type=int, default=20_000,
                   help="buffer rows of the timed relabel (the preset's whole buffer takes minutes on a CPU)")
    args = p.parse_args()
    cfg = make_config(args.env, {}, cpu=not args.gpu_preset)
    env, demo = load_for(cfg)
    n_expert = demo.next_obs.shape[0]
    default = TDIL(cfg, demo.obs_size, demo.action_size).relabel_block(n_expert)
    blocks = [default if b == "default" else int(b) for b in args.blocks.split(",")]
    runs = [int(r) for r in args.runs.split(",")]

    memory = {}
    for b in blocks:
        for r in runs:
            memory[f"{b}x{r}"] = gib = chunk_temp_gib(cfg, env, demo, b, r)
            print(f"block {b} rows, {r} run(s): chunk temp {gib:.2f} GiB", flush=True)
    timers = {b: relabel_timer(cfg, env, demo, b, args.time_rows) for b in blocks}
    ref = timers[blocks[-1]][1]
    max_rel_diff = {b: float(jnp.max(jnp.abs(r - ref) / (jnp.abs(ref) + 1e-6))) for b, (_, r) in timers.items()}
    times = {b: [] for b in blocks}
    for _ in range(args.reps):
        for b in blocks:
            times[b].append(timers[b][0]())
    median = {b: statistics.median(ts) for b, ts in times.items()}
    for b in blocks:
        print(f"block {b} rows: relabel of {args.time_rows:,} + {n_expert} rows {median[b]:.3f} s "
              f"(median of {args.reps}); max rel. diff to block {blocks[-1]}: {max_rel_diff[b]:.1e}", flush=True)
    rec = {
        "card": os.environ.get("TDIL_CARD") or jax.devices()[0].device_kind,
        "commit": os.environ.get("TDIL_COMMIT", ""),
        "command": "python " + " ".join(sys.argv),
        "versions": package_versions(),
        "env": args.env, "preset": "gpu" if args.gpu_preset else "cpu",
        "reward_path": cfg.reward_path, "disc_hidden_sizes": list(cfg.disc_hidden_sizes),
        "buffer_size": cfg.buffer_size, "timed_buffer_rows": args.time_rows, "demo_states": n_expert, "relabel_pairs": RELABEL_PAIRS,
        "default_block_rows": default,
        "chunk_temp_gib": memory,
        "relabel_s_median": {str(b): v for b, v in median.items()},
        "relabel_s_all": {str(b): v for b, v in times.items()},
        "relabel_s_ratio_to_4096": ({str(b): median[b] / median[4096] for b in blocks} if 4096 in median else None),
        "max_rel_diff_rewards": {str(b): v for b, v in max_rel_diff.items()},
    }
    Path(args.out).mkdir(parents=True, exist_ok=True)
    write_json(Path(args.out) / "relabel_memory.json", rec)


if __name__ == "__main__":
    main()
