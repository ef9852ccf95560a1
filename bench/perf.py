"""Speed, measured side by side in one process on one card (issue #10; #5's seed scaling).

Sections (--only picks some; each is timed after warm-up, median of --reps repeats, on
real inputs: states after a warm-up prefill, never all-zero arrays):
  physics  raw MJX env-steps/s of the batched env (random actions, auto-reset) per env and
           num_envs: the floor under every trainer
  sac      our SAC chunk vs brax `sac.train` at brax's hopper settings (128 envs, batch 512,
           0.5 updates per env step); brax's rate is its own progress clock after its first
           report (which includes its compile)
  tdil     the TDIL chunk per reward path, our plain SAC chunk at equal settings, and the
           components of one update timed alone (env step, D update, reward, SAC): ms per
           update and share of the chunk; achieved TFLOP/s of the reward against a bf16
           matmul measured in the same run; compile time and peak GPU memory
  seeds    aggregate env-steps/s and GPU seconds per seed of R vmapped TDIL runs

    python bench/perf.py --out $OUT                       # everything, GPU sizes
    python bench/perf.py --out /tmp/p --tiny              # CPU dry run of the code path
Writes OUT/perf.json (card, commit, command, figures) and OUT/perf.md (tables).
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

from tdil_jax.agent import buffer as buffer_lib  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.envs import BatchedEnv, make_env  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.batching import make_batched, run_keys  # noqa: E402
from tdil_jax.agent.tdil import TDIL, make_tdil_trainer, sample_expert  # noqa: E402
from tdil_jax.agent.trainer import make_sac_trainer  # noqa: E402

BRAX_SETTINGS = dict(num_envs=128, batch_size=512, updates_per_env_step=0.5)


def median_s(fn, reps: int) -> float:
    """Median wall time of `fn()` (blocked until ready) over `reps` calls."""
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def peak_gb():
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use", 0) / 2**30 or None


class Chunked:
    """A donated train_chunk kept warm: `compile_s` is the first call (trace + compile + run)."""

    def __init__(self, chunk, state):
        t = time.perf_counter()
        self.state, _ = chunk(state)
        jax.block_until_ready(self.state)
        self.compile_s = time.perf_counter() - t
        self.chunk = chunk

    def __call__(self):
        self.state, m = self.chunk(self.state)
        return m


# ------------------------------------------------------------------ physics floor

def physics(envs, sizes, steps, reps):
    out = []
    for name in envs:
        env = make_env(name)
        for n in sizes:
            benv = BatchedEnv(env, n, 1000)

            def run(state, key):
                def body(s, k):
                    k_a, k_s = jax.random.split(k)
                    a = jax.random.uniform(k_a, (n, benv.action_size), minval=-1.0, maxval=1.0)
                    s, _, _ = benv.step(s, a, k_s)
                    return s, None
                return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

            f = jax.jit(run, donate_argnums=0)
            state = jax.tree_util.tree_map(jnp.copy, benv.reset(jax.random.PRNGKey(0)))  # no aliased leaves
            t = time.perf_counter()
            state = jax.block_until_ready(f(state, jax.random.PRNGKey(1)))
            compile_s = time.perf_counter() - t
            holder = {"s": state}

            def call():
                holder["s"] = f(holder["s"], jax.random.PRNGKey(2))
                return holder["s"]
            s = median_s(call, reps)
            row = {"env": name, "num_envs": n, "env_steps_per_s": n * steps / s, "compile_s": compile_s}
            out.append(row)
            print("physics", row, flush=True)
    return out


# ------------------------------------------------------------------ SAC vs brax

def sac_vs_brax(env_name, overrides, iterations, reps, brax_steps):
    settings = {**BRAX_SETTINGS, **overrides}
    chunk_steps = settings["num_envs"] * iterations
    cfg = make_config(env_name, dict(settings, chunk_env_steps=chunk_steps, eval_every=chunk_steps))
    tr = make_sac_trainer(cfg)
    c = Chunked(tr.train_chunk, tr.prefill(tr.init(jax.random.PRNGKey(0))))
    s = median_s(c, reps)
    ours = {"env_steps_per_s": chunk_steps / s, "updates_per_s": chunk_steps * cfg.updates_per_env_step / s,
            "compile_s": c.compile_s}
    print("sac ours", ours, flush=True)
    rec = {"ours": ours, "settings": {k: cfg.to_dict()[k] for k in ("num_envs", "batch_size", "updates_per_env_step")}}
    if brax_steps:
        import types

        sys.path.insert(0, str(Path(__file__).parent))
        import sac_vs_brax

        record = {}
        sac_vs_brax.run_brax(types.SimpleNamespace(env=env_name, brax_steps=brax_steps, brax_evals=4, seed=0),
                             record)
        b = record["brax"]
        rec["brax"] = {k: b[k] for k in ("env_steps_per_s", "updates_per_s", "first_progress_s_incl_compile",
                                         "env_steps")}
        rec["ratio_ours_over_brax"] = ours["env_steps_per_s"] / b["env_steps_per_s"]
        print("sac brax", rec["brax"], flush=True)
    return rec


# ------------------------------------------------------------------ TDIL breakdown

def _mlp_flops(d_in, hidden):
    sizes = [d_in, *hidden, 1]
    return sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:]))


def bf16_matmul_tflops(n, reps):
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    a = jax.random.normal(k1, (n, n), jnp.bfloat16)
    b = jax.random.normal(k2, (n, n), jnp.bfloat16)
    f = jax.jit(lambda a, b: jnp.dot(a, b, preferred_element_type=jnp.float32))
    jax.block_until_ready(f(a, b))
    return 2 * n ** 3 / median_s(lambda: f(a, b), reps) / 1e12


def components(cfg, tr, state, n_updates, reps):
    """ms per update of each stage of a TDIL update, each scanned `n_updates` times alone."""
    tdil = TDIL(cfg, tr.sac.obs_size, tr.sac.action_size)
    sac, B, hp = tr.sac, cfg.batch_size, state.hparams
    buf, t = state.buffer, state.extra
    benv = BatchedEnv(tr.env, cfg.num_envs, cfg.episode_length)

    def scanned(body, carry):
        f = jax.jit(lambda c, key: jax.lax.scan(body, c, jax.random.split(key, n_updates))[0])
        jax.block_until_ready(f(carry, jax.random.PRNGKey(0)))
        return 1e3 * median_s(lambda: f(carry, jax.random.PRNGKey(1)), reps) / n_updates

    def disc(t, k):
        return tdil.disc_step(t, buffer_lib.sample(buf, k, B), hp)[0], None

    def reward(acc, k):
        k1, k2 = jax.random.split(k)
        r = tdil.reward(t, buffer_lib.sample(buf, k1, B), hp) + tdil.reward(t, sample_expert(t.expert, k2, B), hp)
        return acc + jnp.sum(r), None

    def sac_part(s, k):
        k1, k2, k3, k4 = jax.random.split(k, 4)
        agent, expert = buffer_lib.sample(buf, k1, B), sample_expert(t.expert, k2, B)
        s, _ = sac.actor_alpha_step(s, agent.obs, k3)
        s, _ = sac.critic_step(s, agent, k4, hp, reward=agent.reward)
        if cfg.expert_critic_step:
            s, _ = sac.critic_step(s, expert, k4, hp, reward=expert.reward)
        if tdil.use_bc:
            s, _ = sac.bc_step(s, expert.obs, expert.action, hp["bc_weight"])
        return sac.target_update(s, hp), None

    def env_step(es, k):
        k1, k2 = jax.random.split(k)
        a = sac.act(state.sac.actor_params, es.obs, k1)
        return benv.step(es, a, k2)[0], None

    G = cfg.updates_per_iteration
    env_ms = scanned(env_step, state.env_state) / G   # one env step serves G updates
    return {"env_step": env_ms, "disc_update": scanned(disc, t), "reward": scanned(reward, jnp.float32(0)),
            "sac_update": scanned(sac_part, state.sac)}


def tdil_section(cfg, env, demo, paths, reps, with_components):
    out = {"settings": {k: cfg.to_dict()[k] for k in ("num_envs", "batch_size", "updates_per_env_step",
                                                       "hidden_sizes", "disc_hidden_sizes", "chunk_env_steps")},
           "demo_states": int(demo.next_obs.shape[0])}
    updates = cfg.iterations_per_chunk * cfg.updates_per_iteration
    sac_tr = make_sac_trainer(cfg, env)
    c = Chunked(sac_tr.train_chunk, sac_tr.prefill(sac_tr.init(jax.random.PRNGKey(0))))
    s = median_s(c, reps)
    out["plain_sac"] = {"env_steps_per_s": cfg.chunk_env_steps / s, "ms_per_update": 1e3 * s / updates,
                        "compile_s": c.compile_s}
    print("plain sac", out["plain_sac"], flush=True)
    flops = 2 * cfg.batch_size * demo.next_obs.shape[0] * _mlp_flops(2 * demo.obs_size, cfg.disc_hidden_sizes)
    for path in paths:  # "split_bf16@50": that path with amortised relabelling every 50 iterations
        name, _, every = path.partition("@")
        pc = dataclasses.replace(cfg, reward_path=name, relabel_every=int(every or 0))
        tr = make_tdil_trainer(pc, demo, env)
        c = Chunked(tr.train_chunk, tr.prefill(tr.init(jax.random.PRNGKey(0))))
        s = median_s(c, reps)
        row = {"env_steps_per_s": pc.chunk_env_steps / s, "ms_per_update": 1e3 * s / updates,
               "compile_s": c.compile_s, "vs_plain_sac": (pc.chunk_env_steps / s) / out["plain_sac"]["env_steps_per_s"],
               "peak_gpu_gb": peak_gb()}
        if with_components and not pc.relabel_every:
            comp = components(pc, tr, c.state, min(updates, 256), reps)
            row["components_ms_per_update"] = comp
            row["shares_of_chunk"] = {k: v / row["ms_per_update"] for k, v in comp.items()}
            row["reward_tflops"] = flops / (comp["reward"] * 1e-3) / 1e12
        out[path] = row
        print("tdil", path, row, flush=True)
    return out


# ------------------------------------------------------------------ vmapped seeds

def seeds_section(cfg, env, demo, counts, reps):
    rows = []
    tr = make_tdil_trainer(cfg, demo, env)
    for R in counts:
        try:
            bt = make_batched(tr, R)
            c = Chunked(bt.train_chunk, bt.prefill(bt.init(run_keys(0, R))))
            s = median_s(c, reps)
        except Exception as e:  # out of memory at large R is a result, not a crash
            rows.append({"seeds": R, "error": f"{type(e).__name__}: {str(e)[:200]}"})
            print("seeds", rows[-1], flush=True)
            break
        agg = R * cfg.chunk_env_steps / s
        rows.append({"seeds": R, "aggregate_env_steps_per_s": agg, "gpu_s_per_seed_per_1M_env_steps": 1e6 / agg,
                     "compile_s": c.compile_s, "peak_gpu_gb": peak_gb()})
        print("seeds", rows[-1], flush=True)
        del c, bt
    return rows


# ------------------------------------------------------------------ report

def markdown(rec) -> str:
    lines = [f"Card: {rec['card']}; commit {rec['commit'][:10]}; `{rec['command']}`", ""]
    if "physics" in rec:
        lines += ["| env | num_envs | env-steps/s | compile s |", "|---|---|---|---|"]
        lines += [f"| {r['env']} | {r['num_envs']} | {r['env_steps_per_s']:,.0f} | {r['compile_s']:.1f} |"
                  for r in rec["physics"]]
        lines.append("")
    if "sac" in rec:
        o, b = rec["sac"]["ours"], rec["sac"].get("brax")
        st = rec["sac"]["settings"]
        lines += [f"| SAC, {st['num_envs']} envs, batch {st['batch_size']}, {st['updates_per_env_step']} upd/step "
                  f"| env-steps/s | updates/s | compile s |",
                  "|---|---|---|---|", f"| ours | {o['env_steps_per_s']:,.0f} | {o['updates_per_s']:,.0f} | "
                  f"{o['compile_s']:.1f} |"]
        if b:
            lines.append(f"| brax sac.train | {b['env_steps_per_s']:,.0f} | {b['updates_per_s']:,.0f} | "
                         f"{b['first_progress_s_incl_compile']:.1f} (first report) |")
            lines.append(f"\nratio ours / brax: {rec['sac']['ratio_ours_over_brax']:.2f} (target >= 1.5)")
        lines.append("")
    for key in ("tdil_fast_default", "tdil_reference"):
        if key not in rec:
            continue
        t = rec[key]
        lines += [f"TDIL ({key}: {t['settings']}, {t['demo_states']} demo states)", "",
                  "| reward path | env-steps/s | ms/update | vs plain SAC | env | D update | reward | SAC | "
                  "reward TFLOP/s | compile s | peak GB |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        ps = t["plain_sac"]
        lines.append(f"| (plain SAC) | {ps['env_steps_per_s']:,.0f} | {ps['ms_per_update']:.3f} | 1.00 | | | | | | "
                     f"{ps['compile_s']:.1f} | |")
        for path, r in t.items():
            if not isinstance(r, dict) or "vs_plain_sac" not in r:
                continue
            sh = r.get("shares_of_chunk", {})
            cells = [f"{sh[k]:.0%}" if k in sh else "" for k in ("env_step", "disc_update", "reward", "sac_update")]
            tf = f"{r['reward_tflops']:.1f}" if "reward_tflops" in r else ""
            pk = f"{r['peak_gpu_gb']:.1f}" if r.get("peak_gpu_gb") else ""
            lines.append(f"| {path} | {r['env_steps_per_s']:,.0f} | {r['ms_per_update']:.3f} | {r['vs_plain_sac']:.2f} | "
                         + " | ".join(cells) + f" | {tf} | {r['compile_s']:.1f} | {pk} |")
        lines.append("")
    if "bf16_matmul_tflops" in rec:
        lines += [f"bf16 matmul ({rec['bf16_matmul_n']}^3) in the same run: {rec['bf16_matmul_tflops']:.0f} TFLOP/s", ""]
    if "seeds" in rec:
        lines += ["| seeds | aggregate env-steps/s | GPU s per seed per 1M env steps | compile s | peak GB |",
                  "|---|---|---|---|---|"]
        for r in rec["seeds"]:
            if "error" in r:
                lines.append(f"| {r['seeds']} | {r['error']} | | | |")
            else:
                lines.append(f"| {r['seeds']} | {r['aggregate_env_steps_per_s']:,.0f} | "
                             f"{r['gpu_s_per_seed_per_1M_env_steps']:.1f} | {r['compile_s']:.1f} | "
                             f"{(r['peak_gpu_gb'] or 0):.1f} |")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--only", default="physics,sac,tdil,seeds")
    p.add_argument("--env", default="hopper")
    p.add_argument("--demo", default="", help="demo for the TDIL sections (default: the shipped one)")
    p.add_argument("--physics-envs", default="hopper,humanoid")
    p.add_argument("--physics-sizes", default="1,16,128,1024,4096")
    p.add_argument("--physics-steps", type=int, default=200)
    p.add_argument("--brax-steps", type=int, default=300_000, help="0 skips brax")
    p.add_argument("--paths", default="faithful,split,split_bf16,split_bf16@50",
                   help="reward paths; PATH@K adds amortised relabelling every K iterations")
    p.add_argument("--reference", action="store_true", help="also time TDIL at the reference's settings")
    p.add_argument("--seeds", default="1,4,16,64")
    p.add_argument("--chunk-iterations", type=int, default=40, help="iterations per timed chunk")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--tiny", action="store_true", help="CPU dry run: tiny sizes everywhere")
    args = p.parse_args()
    only = set(args.only.split(","))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rec = {"card": jax.devices()[0].device_kind, "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions()}
    tiny = dict(num_envs=4, batch_size=32, hidden_sizes=(32, 32), disc_hidden_sizes=(32, 32),
                warmup_steps=64, buffer_size=4096) if args.tiny else {}

    def save():
        write_json(out / "perf.json", rec)
        (out / "perf.md").write_text(markdown(rec))

    if "physics" in only:
        rec["physics"] = physics(args.physics_envs.split(","), [int(s) for s in args.physics_sizes.split(",")],
                                 args.physics_steps, args.reps)
        save()
    if "sac" in only:
        rec["sac"] = sac_vs_brax(args.env, tiny, args.chunk_iterations, args.reps, args.brax_steps)
        save()
    if "tdil" in only or "seeds" in only:
        base = make_config(args.env, {"demo": args.demo, **tiny})
        env, demo = load_for(base)
        n = base.num_envs
        fast = dataclasses.replace(base, chunk_env_steps=n * args.chunk_iterations,
                                   eval_every=n * args.chunk_iterations)
    if "tdil" in only:
        rec["bf16_matmul_n"] = 1024 if args.tiny else 8192
        rec["bf16_matmul_tflops"] = bf16_matmul_tflops(rec["bf16_matmul_n"], args.reps)
        rec["tdil_fast_default"] = tdil_section(fast, env, demo, args.paths.split(","), args.reps, True)
        save()
        if args.reference:  # the reference setting: 1 env, 1 update per env step, batch 256
            ref = dataclasses.replace(fast, num_envs=1, updates_per_env_step=1.0, batch_size=256 if not args.tiny else 32,
                                      chunk_env_steps=args.chunk_iterations * 5, eval_every=args.chunk_iterations * 5,
                                      warmup_steps=max(fast.warmup_steps, 256 if not args.tiny else 32))
            rec["tdil_reference"] = tdil_section(ref, env, demo, args.paths.split(","), args.reps, True)
            save()
    if "seeds" in only:
        rec["seeds_settings"] = {"reward_path": "split_bf16", **fast.to_dict()}
        rec["seeds"] = seeds_section(dataclasses.replace(fast, reward_path="split_bf16"), env, demo,
                                     [int(s) for s in args.seeds.split(",")], args.reps)
        save()
    save()
    print("\n" + markdown(rec))


if __name__ == "__main__":
    main()
