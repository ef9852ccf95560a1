"""What a saved policy does in its MJX env, episode by episode: length, return, why it ended,
torso height range, mean forward velocity and control cost (issue 30: why the ant expert
stands still).

    python bench/episode_stats.py RUN [--which oracle] [--episodes 5] [--out stats.json]

RUN is an expert or single-run training directory; `--which` picks its last, oracle or blind
policy (`tdil_jax.evaluate.load_selected`). Deterministic actions, reset keys PRNGKey(100 + i),
the product's env (`tdil_jax.envs.make_env`, so ant terminates when unhealthy). Reads brax's
per-step `metrics` where the env has them (`x_velocity`, `reward_ctrl`); the torso is body 0
of the pipeline state.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jax
import numpy as np

from tdil_jax.run import cli
from tdil_jax.run.rundir import RunDir
from tdil_jax import evaluate
from tdil_jax.envs import make_env
from tdil_jax.io import write_json


def episode_stats(reset, step, act, key, length: int) -> dict:
    """One episode of `act(obs)` with the env's jitted `reset` and `step`: its per-step
    quantities reduced to a row."""
    s = reset(key)
    ret, z, vx, ctrl, t = 0.0, [], [], [], 0
    for t in range(1, length + 1):
        s = step(s, act(s.obs))
        ret += float(s.reward)
        z.append(float(s.pipeline_state.x.pos[0, 2]))
        vx.append(float(s.metrics.get("x_velocity", np.nan)))
        ctrl.append(float(s.metrics.get("reward_ctrl", np.nan)))
        if float(s.done):
            break
    z = np.asarray(z)
    return {"length": t, "return": ret, "terminated": bool(float(s.done)),
            "torso_z_min": float(z.min()), "torso_z_mean": float(z.mean()), "torso_z_max": float(z.max()),
            "x_velocity_mean": float(np.nanmean(vx)), "ctrl_reward_mean": float(np.nanmean(ctrl))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("--which", default="oracle", help="last | oracle | blind")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--out", default=None, help="write the rows as JSON here")
    args = p.parse_args(argv)
    return cli.main_guard(lambda: _main(args), False)


def _main(args) -> int:
    run = RunDir(args.run)
    cfg = run.config(flag="episode_stats")
    env = make_env(cfg.env)
    sac, params, step = evaluate.load_selected(run, args.which, cfg, env.observation_size, env.action_size)
    actor = params["actor"]
    act = jax.jit(lambda o: sac.act_deterministic(actor, o[None])[0])
    reset, step_fn = jax.jit(env.reset), jax.jit(env.step)
    rows = [episode_stats(reset, step_fn, act, jax.random.PRNGKey(100 + i), cfg.episode_length)
            for i in range(args.episodes)]
    for i, r in enumerate(rows):
        print(f"episode {i}: length {r['length']}, return {r['return']:.1f}"
              f"{' (terminated)' if r['terminated'] else ''}, torso z {r['torso_z_min']:.2f}/"
              f"{r['torso_z_mean']:.2f}/{r['torso_z_max']:.2f} (min/mean/max), x velocity "
              f"{r['x_velocity_mean']:.3f}, ctrl reward {r['ctrl_reward_mean']:.3f}")
    if args.out:
        write_json(Path(args.out), {"card": f"{jax.devices()[0].device_kind} ({os.cpu_count()} cores)",
                                    "commit": os.environ.get("TDIL_COMMIT", "unknown"),
                                    "command": " ".join(["python", *sys.argv]),
                                    "run": str(run), "which": args.which, "policy_env_steps": int(step),
                                    "env": cfg.env, "episodes": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
