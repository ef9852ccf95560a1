"""TDIL+BC on MJX hopper, R seeds in one program, against the clock (issue #17 stage 1).

Part 1: the reward alone per path, timed per gradient update: faithful / split / split_bf16
evaluate 2 batches x N expert states each update; the amortised path (`relabel_every=K`)
instead pays R_TDIL for the num_envs new transitions per iteration plus a whole-buffer
relabel every K iterations (timed on a block, scaled to the buffer's fill).
Part 2: R seeds of tdil+bc batched over a run axis (`batching.make_batched`), one chunk at a
time until --budget-s of wall clock (compile included) would be exceeded, an evaluation of
every seed after every chunk. The JSON is rewritten after every chunk, so a killed command
still leaves its partial curve. The run's steady chunks give the ms per update of the whole
train_step, so the reward share of the run's path is measured, not guessed.
Part 3 (if time is left): one faithful-path chunk of a single seed, timed, for its share.

    python bench/hopper_seeds.py --out $OUT --seeds 5 --budget-s 420
    python bench/hopper_seeds.py --out /tmp/h --env point --tiny --budget-s 60    # CPU dry run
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
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.agent import rewards as rewards_lib  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.runs import eval_key  # noqa: E402
from tdil_jax.run.metrics import eval_row  # noqa: E402
from tdil_jax.agent.networks import PairDiscriminator  # noqa: E402
from tdil_jax.run.batching import make_batched  # noqa: E402
from tdil_jax.agent.tdil import make_tdil_trainer  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from perf import Chunked, _mlp_flops, median_s  # noqa: E402

T0 = time.time()


def reward_timings(cfg, demo, reps: int) -> dict:
    """ms per update of the reward alone, for each path and for the amortised scheme."""
    net = PairDiscriminator(tuple(cfg.disc_hidden_sizes))
    d = demo.obs_size
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, d)), jnp.zeros((1, d)))
    expert = jnp.asarray(demo.next_obs)
    n = int(expert.shape[0])
    base = jnp.asarray(demo.obs).mean(0)
    pair_flops = _mlp_flops(2 * d, cfg.disc_hidden_sizes)
    out = {"expert_states": n, "batch_size": cfg.batch_size, "pair_mflop_faithful": pair_flops / 1e6}

    def timed(path, rows):
        x = jax.random.normal(jax.random.PRNGKey(1), (rows, d)) + base
        f = jax.jit(lambda p, x, e: rewards_lib.tdil_reward(net.apply, p, x, e, path))
        jax.block_until_ready(f(params, x, expert))
        return median_s(lambda: f(params, x, expert), reps)

    for path in ("faithful", "split", "split_bf16"):
        s = timed(path, 2 * cfg.batch_size)
        out[path] = {"ms_per_update": 1e3 * s, "tflops": 2 * cfg.batch_size * n * pair_flops / s / 1e12}
        print(f"[{time.time() - T0:6.1f}s] reward {path}: {out[path]}", flush=True)
    k, g = cfg.relabel_every or 50, cfg.updates_per_iteration
    block = 4096
    insert_s = timed(cfg.reward_path, cfg.num_envs)
    block_s = timed(cfg.reward_path, block)
    fill = min(cfg.buffer_size, cfg.total_env_steps // 2)  # the mean fill over a run
    relabel_s = block_s * (-(-fill // block))
    out[f"amortised_{cfg.reward_path}@{k}"] = {
        "ms_per_update": 1e3 * (insert_s / g + relabel_s / (k * g)),
        "insert_ms_per_iteration": 1e3 * insert_s, "relabel_block_ms": 1e3 * block_s,
        "relabel_ms_at_mean_fill": 1e3 * relabel_s, "mean_fill": fill, "K": k, "updates_per_iteration": g}
    print(f"[{time.time() - T0:6.1f}s] reward amortised: {out[f'amortised_{cfg.reward_path}@{k}']}", flush=True)
    return out


def run_seeds(cfg, env, demo, seeds: int, deadline: float, rec: dict, save) -> None:
    """R seeds in one program, a chunk at a time, until the next chunk would pass `deadline`."""
    demo_return = float(np.mean(demo.episode_return))
    bt = make_batched(make_tdil_trainer(cfg, demo, env), seeds)
    keys = jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(seeds)])
    t_start = time.time()
    states = bt.prefill(bt.init(keys))
    jax.block_until_ready(states)
    run = rec["run"] = {"seeds": seeds, "prefill_s_incl_compile": time.time() - t_start, "chunks": []}
    updates = cfg.iterations_per_chunk * cfg.updates_per_iteration
    last_chunk_s = None
    for c in range(cfg.num_chunks):
        if last_chunk_s is not None and time.time() + 1.2 * last_chunk_s > deadline:
            break
        t0 = time.time()
        states, m = bt.train_chunk(states)
        m = jax.device_get(m)
        chunk_s = time.time() - t0
        steps = int(jax.device_get(states.env_steps[0]))
        t1 = time.time()
        ev = jax.device_get(bt.evaluate(states, jax.vmap(jax.random.fold_in, (None, 0))(
            eval_key(cfg.seed, steps), jnp.arange(seeds, dtype=jnp.uint32))))
        eval_s = time.time() - t1
        last_chunk_s = chunk_s + eval_s
        per_seed = []
        for i in range(seeds):
            row = eval_row({k: v[i] for k, v in ev.items()}, demo_return)
            per_seed.append({"return": row["eval/return"], "normalized": row["eval/normalized_return"],
                             **{k: row[k] for k in ("eval/tdil_return", "eval/expert_score",
                                                    "eval/relative_reward") if k in row},
                             **{k: float(v[i]) for k, v in m.items()}})
        norm = [p["normalized"] for p in per_seed]
        run["chunks"].append({"env_steps": steps, "wall_clock_s": time.time() - t_start,
                              "chunk_s": chunk_s, "eval_s": eval_s, "ms_per_update": 1e3 * chunk_s / updates,
                              "mean_normalized": float(np.mean(norm)), "std_normalized": float(np.std(norm)),
                              "per_seed": per_seed})
        save()
        print(f"[{time.time() - T0:6.1f}s] chunk {c}: {steps:,} env steps/seed, {chunk_s:.1f} s "
              f"(+{eval_s:.1f} eval), normalised {np.mean(norm):.3f} ± {np.std(norm):.3f} "
              f"[{', '.join(f'{x:.2f}' for x in norm)}]; acc pos/easy/hard "
              f"{np.mean(m.get('td/acc_pos', np.nan)):.3f}/{np.mean(m.get('td/acc_easy', np.nan)):.3f}/"
              f"{np.mean(m.get('td/acc_hard', np.nan)):.3f}, r agent/expert "
              f"{np.mean(m['reward/agent']):.1f}/{np.mean(m['reward/expert']):.1f}, kept "
              f"{np.mean(m['actor_filter_kept']):.2f}", flush=True)
    ch = run["chunks"]
    steady = [x["ms_per_update"] for x in ch[1:]] or [x["ms_per_update"] for x in ch]
    run["ms_per_update_steady"] = float(np.median(steady)) if steady else None
    run["first_chunk_s_incl_compile"] = ch[0]["chunk_s"] if ch else None
    reach = next((x for x in ch if x["mean_normalized"] >= 0.9), None)
    run["reached_0.9_mean"] = None if reach is None else {"env_steps": reach["env_steps"],
                                                          "wall_clock_s": reach["wall_clock_s"]}
    run["final_mean_normalized"] = ch[-1]["mean_normalized"] if ch else None
    run["best_mean_normalized"] = max((x["mean_normalized"] for x in ch), default=None)


def time_chunk(cfg, env, demo, iterations: int, reps: int) -> dict:
    """ms per update of a single-seed chunk of `iterations` iterations (compile excluded)."""
    c = dataclasses.replace(cfg, chunk_env_steps=cfg.num_envs * iterations,
                            eval_every=cfg.num_envs * iterations)
    tr = make_tdil_trainer(c, demo, env)
    chunk = Chunked(tr.train_chunk, tr.prefill(tr.init(jax.random.PRNGKey(0))))
    s = median_s(chunk, reps)
    return {"ms_per_update": 1e3 * s / (iterations * c.updates_per_iteration), "compile_s": chunk.compile_s,
            "iterations": iterations}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--env", default="hopper")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--budget-s", type=float, default=420, help="wall clock for the whole script")
    p.add_argument("--reward-path", default="split_bf16")
    p.add_argument("--relabel-every", type=int, default=50)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--tiny", action="store_true", help="CPU dry run: tiny sizes")
    args = p.parse_args()
    tiny = dict(num_envs=4, batch_size=32, hidden_sizes=(32, 32), disc_hidden_sizes=(32, 32),
                warmup_steps=64, buffer_size=4096, chunk_env_steps=256, eval_every=256,
                eval_episodes=2, episode_length=50) if args.tiny else {}
    overrides = {**tiny, "reward_path": args.reward_path, "relabel_every": args.relabel_every,
                 **dict(kv.split("=", 1) for kv in args.set)}
    cfg = make_config(args.env, overrides)
    cfg = dataclasses.replace(cfg, eval_every=cfg.chunk_env_steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rec = {"card": jax.devices()[0].device_kind, "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions(), "config": cfg.to_dict()}
    path_json = out / f"hopper_seeds_{args.env}.json"

    def save():
        write_json(path_json, rec)

    env, demo = load_for(cfg)
    rec["demo_return"] = float(np.mean(demo.episode_return))
    rec["reward_alone"] = reward_timings(cfg, demo, args.reps)
    save()
    deadline = T0 + args.budget_s
    try:
        run_seeds(cfg, env, demo, args.seeds, deadline - 60, rec, save)
    finally:
        save()
    left = deadline - time.time()
    if left > 45:
        try:
            rec["faithful_chunk_single_seed"] = time_chunk(
                dataclasses.replace(cfg, reward_path="faithful", relabel_every=0), env, demo, 5, 3)
            rec["run_path_chunk_single_seed"] = time_chunk(cfg, env, demo, 5, 3)
        except Exception as e:  # noqa: BLE001 - a timing that fails must not lose the run
            rec["faithful_chunk_single_seed"] = {"error": repr(e)}
        save()
    r = rec["run"]
    ra = rec["reward_alone"]
    print("\n| reward path | reward ms/update | TFLOP/s | share of the run's ms/update |")
    print("|---|---|---|---|")
    ms = r.get("ms_per_update_steady") or float("nan")
    for k, v in ra.items():
        if isinstance(v, dict):
            print(f"| {k} | {v['ms_per_update']:.3f} | {v.get('tflops', float('nan')):.1f} | "
                  f"{v['ms_per_update'] / (ms / args.seeds):.2f} (per seed) |")
    for ch in r["chunks"]:
        print(f"| {ch['env_steps']:,} steps | {ch['wall_clock_s']:.0f} s | "
              f"{ch['mean_normalized']:.3f} ± {ch['std_normalized']:.3f} |")
    print(f"reached 0.9: {r['reached_0.9_mean']}; final {r['final_mean_normalized']}; "
          f"ms/update ({args.seeds} seeds) {ms:.2f}; faithful single seed {rec.get('faithful_chunk_single_seed')}")


if __name__ == "__main__":
    main()
