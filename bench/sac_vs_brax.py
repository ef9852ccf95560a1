"""Our SAC against `brax.training.agents.sac.train` on MJX hopper, in one process on one card.

Same settings for both: 128 envs, batch 512, 0.5 gradient updates per env step (64 per
iteration), 3x256 networks, lr 3e-4, gamma 0.99, tau 0.005, 8192 warm-up steps, 1M buffer,
deterministic evaluation of 1000-step episodes. Our run doubles as the hopper expert: it
trains up to --ours-steps (or --ours-budget-s) and, with --collect K, writes K demos from
the best-evaluated policy. Writes JSON (and our run's files) under --out as it goes.

    python bench/sac_vs_brax.py --out $OUT --brax-steps 1000000 --ours-steps 3000000 --collect 3
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos
from tdil_jax.run import loop  # noqa: E402
from tdil_jax.io.checkpoint import Checkpointer  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.envs import env_kwargs, task_env  # noqa: E402
from tdil_jax.expert import collect_demos  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.agent.trainer import make_sac_trainer  # noqa: E402

SETTINGS = dict(num_envs=128, batch_size=512, updates_per_env_step=0.5, hidden_sizes=(256, 256, 256),
                actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, gamma=0.99, tau=0.005, warmup_steps=8192,
                buffer_size=1_000_000, eval_episodes=10, episode_length=1000)
# --sizes textbook: the C-physics hopper expert's SAC (bench/sac_backbone.py's TEXTBOOK), for the
# CPU backbone parity of issue 44: one env, batch 256, 2 x 256, one update per env step
TEXTBOOK = dict(SETTINGS, num_envs=1, batch_size=256, updates_per_env_step=1.0, hidden_sizes=(256, 256),
                warmup_steps=5000, eval_episodes=5)


def commit() -> str:
    if os.environ.get("TDIL_COMMIT"):
        return os.environ["TDIL_COMMIT"]
    try:
        return subprocess.check_output(["git", "rev-parse", "HEAD"], text=True,
                                       cwd=Path(__file__).parent).strip()
    except Exception:
        return "unknown"


def steady_rate(points):
    """env-steps/s between the second and the last progress point (excludes compile)."""
    if len(points) < 3:
        return float("nan")
    (s0, t0), (s1, t1) = points[1], points[-1]
    return (s1 - s0) / max(t1 - t0, 1e-9)


def run_ours(args, out: Path, record):
    cfg = make_config(args.env, dict(SETTINGS, total_env_steps=args.ours_steps, seed=args.seed,
                                     unhealthy_termination=args.form,
                                     chunk_env_steps=25_600, eval_every=51_200,
                                     checkpoint_every=10**9))
    trainer = make_sac_trainer(cfg)
    run_dir = Path(args.run_dir) if args.run_dir else out / "ours_run"
    res = loop.run(trainer, run_dir, quiet=True, deadline_s=args.ours_budget_s,
                   run_info={"algo": "sac-expert", "env_kwargs": env_kwargs(cfg.env)})
    hist = res.history
    for name in ("metrics.jsonl", "learning_curve.png"):
        if run_dir != out and (run_dir / name).exists():
            shutil.copy(run_dir / name, out / f"ours_{name}")
    points = [(h["env_steps"], h["time_s"]) for h in hist]
    best = max(hist, key=lambda h: h["eval/return"])
    reach = next((h for h in hist if h["eval/return"] >= 3000), None)
    record["ours"] = {
        "settings": cfg.to_dict(), "env_steps": int(res.state.env_steps), "wall_clock_s": res.wall_clock_s,
        "grad_steps": int(res.state.grad_steps),
        "first_chunk_s_incl_compile": res.compile_s,
        "env_steps_per_s": steady_rate(points),
        "updates_per_s": steady_rate(points) * cfg.updates_per_env_step,
        "curve": [[h["env_steps"], h["time_s"], h["eval/return"]] for h in hist],
        "best_eval_return": best["eval/return"], "best_at_env_steps": best["env_steps"],
        "reached_3000": None if reach is None else {"env_steps": reach["env_steps"],
                                                    "wall_clock_s": reach["time_s"]},
    }
    if args.collect:
        params = Checkpointer(run_dir / "policies", keep=None).restore(best["env_steps"],
                                                                      res.state.sac.actor_params)
        episodes = collect_demos(trainer, params, args.collect, args.seed)
        meta = {"env": cfg.env, "env_kwargs": env_kwargs(cfg.env), "episode_length": cfg.episode_length,
                "expert_algo": "sac (tdil_jax.expert settings of bench/sac_vs_brax.py)",
                "expert_env_steps": best["env_steps"], "expert_wall_clock_s": best["time_s"],
                "expert_eval_return": best["eval/return"], "device": jax.devices()[0].device_kind,
                "config": cfg.to_dict(), "versions": package_versions(), "commit": commit()}
        demos.save(out / f"{cfg.env}.npz", episodes, meta)
        np.savez(out / f"{cfg.env}_expert_actor.npz",
                 **{"/".join(str(getattr(k, 'key', k)) for k in path): np.asarray(v)
                    for path, v in jax.tree_util.tree_flatten_with_path(params)[0]})
        record["ours"]["demo_returns"] = [float(np.sum(e["reward"])) for e in episodes]
    print(f"ours: {record['ours']['env_steps']} steps, {record['ours']['env_steps_per_s']:.0f} steps/s, "
          f"best {best['eval/return']:.1f}", flush=True)


def _jax_compat_for_brax():
    """brax 0.14 still calls `jax.device_put_replicated`, which newer jax removed. Supply
    the documented drop-in: stack one copy per device (pmap shards the leading axis)."""
    import jax.numpy as jnp

    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        def device_put_replicated(x, devices):
            return jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)
        jax.device_put_replicated = device_put_replicated


def run_brax(args, record, path=None, key="brax"):
    _jax_compat_for_brax()
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac_train

    env = task_env(make_config(args.env, {"unhealthy_termination": args.form}))
    points, evals = [], []
    t_start = time.time()

    def progress(num_steps, metrics):
        t = time.time() - t_start
        points.append((int(num_steps), t))
        if "eval/episode_reward" in metrics:
            evals.append([int(num_steps), t, float(metrics["eval/episode_reward"])])
        print(f"brax: {num_steps} steps {t:.0f}s {metrics.get('eval/episode_reward')}", flush=True)
        if path is not None:  # a cut-off command still leaves brax's curve so far
            record[key] = {"env_steps": int(num_steps), "wall_clock_s": t, "curve": evals, "partial": True,
                           "seed": args.seed}
            write_json(path, record)

    s = SETTINGS
    sac_train.train(
        environment=env, num_timesteps=args.brax_steps, episode_length=s["episode_length"],
        num_envs=s["num_envs"], num_eval_envs=s["eval_episodes"], learning_rate=s["actor_lr"],
        discounting=s["gamma"], seed=args.seed, batch_size=s["batch_size"], num_evals=args.brax_evals,
        normalize_observations=False, reward_scaling=1.0, tau=s["tau"],
        min_replay_size=s["warmup_steps"], max_replay_size=s["buffer_size"],
        grad_updates_per_step=int(s["num_envs"] * s["updates_per_env_step"]), deterministic_eval=True,
        network_factory=functools.partial(sac_networks.make_sac_networks,
                                          hidden_layer_sizes=s["hidden_sizes"]),
        progress_fn=progress)
    record[key] = {"env_steps": points[-1][0] if points else 0, "wall_clock_s": time.time() - t_start,
                      "seed": args.seed,
                      "first_progress_s_incl_compile": points[0][1] if points else None,
                      "env_steps_per_s": steady_rate(points),
                      "updates_per_s": steady_rate(points) * s["updates_per_env_step"],
                      "curve": evals}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="hopper")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--form", default="task", help="Config.unhealthy_termination of both runs' env")
    p.add_argument("--ours-steps", type=int, default=3_000_000)
    p.add_argument("--ours-budget-s", type=float, default=None)
    p.add_argument("--brax-steps", type=int, default=1_000_000)
    p.add_argument("--brax-evals", type=int, default=11)
    p.add_argument("--collect", type=int, default=0)
    p.add_argument("--skip-brax", action="store_true")
    p.add_argument("--sizes", choices=("gpu", "textbook"), default="gpu",
                   help="gpu: 128 envs, batch 512 (the default); textbook: one env, batch 256 (CPU parity)")
    p.add_argument("--brax-only-seeds", type=int, default=0, metavar="K",
                   help="skip our run; brax alone for seeds --seed .. --seed + K-1, one after another")
    p.add_argument("--run-dir", default=None, help="where our run keeps checkpoints (default: OUT/ours_run)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"card": jax.devices()[0].device_kind, "commit": commit(), "command": " ".join(sys.argv),
              "versions": package_versions(), "settings": {k: list(v) if isinstance(v, tuple) else v
                                                           for k, v in SETTINGS.items()}}
    if args.sizes == "textbook":
        SETTINGS.clear()
        SETTINGS.update(TEXTBOOK)
        record["settings"] = {k: list(v) if isinstance(v, tuple) else v for k, v in SETTINGS.items()}
    record["form"] = args.form
    path = out / f"sac_vs_brax_{args.env}.json"
    if args.brax_only_seeds:
        first = args.seed
        for i in range(args.brax_only_seeds):
            args.seed = first + i
            run_brax(args, record, path, key=f"brax_seed{args.seed}")
            write_json(path, record)
        return
    run_ours(args, out, record)
    write_json(path, record)
    if not args.skip_brax:
        run_brax(args, record, path)
        # eval return at equal env steps: ours at the first eval at or after brax's last
        b_last = record["brax"]["curve"][-1] if record["brax"]["curve"] else None
        if b_last:
            ours_eq = next((c for c in record["ours"]["curve"] if c[0] >= b_last[0]), None)
            record["equal_steps"] = {"brax": b_last, "ours": ours_eq}
        record["ratio_env_steps_per_s"] = record["ours"]["env_steps_per_s"] / record["brax"]["env_steps_per_s"]
        write_json(path, record)
    o, b = record["ours"], record.get("brax", {})
    print("\n| | env-steps/s | updates/s | first chunk (compile) s | best return |")
    print("|---|---|---|---|---|")
    print(f"| ours | {o['env_steps_per_s']:.0f} | {o['updates_per_s']:.0f} | {o['first_chunk_s_incl_compile']:.1f} | {o['best_eval_return']:.1f} |")
    if b:
        print(f"| brax | {b['env_steps_per_s']:.0f} | {b['updates_per_s']:.0f} | {b['first_progress_s_incl_compile']:.1f} | {max((c[2] for c in b['curve']), default=float('nan')):.1f} |")
        print(f"ratio ours/brax env-steps/s: {record['ratio_env_steps_per_s']:.2f}; equal steps: {record.get('equal_steps')}")
    print(f"ours reached 3000: {o['reached_3000']}; demo returns: {o.get('demo_returns')}")


if __name__ == "__main__":
    main()
