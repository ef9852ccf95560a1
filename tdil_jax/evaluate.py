"""Evaluate a run's selected policy: seeded episodes, returns, relative reward, a video.

    python -m tdil_jax.evaluate runs/hopper-tdil+bc-seed0                   # last policy
    python -m tdil_jax.evaluate RUN_DIR --which blind --episodes 20
    python -m tdil_jax.evaluate RUN_DIR --which oracle --video hopper.mp4   # MUJOCO_GL=egl
    python -m tdil_jax.evaluate SWEEP_DIR --run 3 --which blind            # run 3 of --seeds/--sweep

Episodes start with the run's `eval_random_steps` random actions (door: 5, as the paper
evaluates); envs with a success signal also report the success rate.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported; use osmesa where EGL is missing

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.config import algorithms
from tdil_jax.run import cli
from tdil_jax import demos
from tdil_jax.envs import BatchedEnv, task_env
from tdil_jax.io import write_json
from tdil_jax.run.metrics import BLIND_KEY, SUCCESS_KEY, eval_row
from tdil_jax.run.metrics import protocol_names
from tdil_jax.agent.rollout import make_config_evaluator, rollout_sim_states
from tdil_jax.agent.sac import SAC
from tdil_jax.run.rundir import RunDir



def run_algorithm(rd: RunDir):
    """The registered algorithm that made the run (None: an expert, plain SAC)."""
    return algorithms.by_method(rd.algo)


def load_selected(rd: RunDir, which: str, cfg, obs_size: int, action_size: int, run=None):
    """(SAC, the params saved for `which`, their step): the actor and what the run's algorithm
    keeps beside it (`Algorithm.rebuild`, built by the training factory); in a --seeds/--sweep
    directory, those of run `run` (its id, the `seed` of its metrics rows)."""
    algo = run_algorithm(rd)
    if which == "blind" and (algo is None or algo.scorer is None):
        raise cli.UsageError(f"--which blind: the {rd.algo!r} run in {str(rd)!r} has no blind selection "
                             f"(its algorithm has no score for it); use --which last or oracle")
    sac = SAC(cfg, obs_size, action_size)
    like = {"actor": sac.init(jax.random.PRNGKey(0)).actor_params,
            **({} if algo is None else algo.rebuild(cfg, obs_size, action_size))}
    params, step = rd.selected(which, like, run)
    return sac, params, step


def _protocols(flag, cfg) -> tuple[str, ...]:
    """--protocols: the run's own protocols by default, none for 'none', else the listed ones
    (checked: a bad one is refused with the form to write)."""
    from tdil_jax.envs.protocols import ProtocolError, parse_all

    if flag is None:
        return tuple(cfg.eval_protocols)
    specs = () if flag.strip().lower() == "none" else tuple(x.strip() for x in flag.split(",") if x.strip())
    try:
        ps = parse_all(specs, cfg.episode_length)
        if any(p.kind == "reset_noise" for p in ps):
            dataclasses.replace(cfg, eval_protocols=specs)   # the env must have a reset-noise scale
    except (ProtocolError, ValueError) as e:
        raise cli.UsageError(f"--protocols {flag!r}: {e}") from None
    return specs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tdil_jax.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir")
    p.add_argument("--which", default="last", help="last | oracle | blind")
    p.add_argument("--run", type=int, default=None, metavar="I",
                   help="in a --seeds/--sweep directory: the run to evaluate (the `seed` of its metrics rows)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", default=None, metavar="FILE.mp4", help="write a rendered rollout")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--protocols", default=None, metavar="P1,P2",
                   help="perturbed evaluations beside the nominal one, e.g. random_start:20,reset_noise:0.05 "
                        "(tdil_jax.envs.protocols); default: the run's eval_protocols; 'none': nominal only")
    p.add_argument("--json", default=None, help="also write the results as JSON here")
    p.add_argument("--debug", action="store_true")
    args = p.parse_args(argv)
    return cli.main_guard(lambda: _main(args), args.debug)


def _main(args) -> int:
    if args.episodes <= 0:
        raise cli.UsageError("--episodes must be a positive integer")
    rd = RunDir(args.run_dir)
    cfg, run = rd.config(flag="evaluate", state=False), rd.path
    env = task_env(cfg)
    b = BatchedEnv(env, 1, cfg.episode_length)
    sac, params, step = load_selected(rd, args.which, cfg, b.obs_size, b.action_size, args.run)
    cfg = rd.run_config(cfg, args.run)  # a program's run: its own seed and swept value
    algo = run_algorithm(rd)
    score_fn, score_params, expert_score = None, None, None
    if algo is not None and algo.scorer is not None:   # the relative reward of blind selection
        demo_next = jnp.asarray(demos.load_for(cfg)[1].next_obs)
        score_fn, params_of = algo.scorer(cfg, b.obs_size, b.action_size)
        score_params = params_of(params, demo_next)
        expert_score = float(score_fn(score_params, demo_next).sum())
    protocols = _protocols(args.protocols, cfg)
    evaluate = jax.jit(make_config_evaluator(cfg, env, sac.act_deterministic, score_fn=score_fn,
                                             protocols=protocols, episodes=args.episodes))
    ev = jax.device_get(evaluate(params["actor"], jax.random.PRNGKey(args.seed), score_params))
    if expert_score is not None:
        ev["expert_score"] = expert_score
    row = eval_row(ev)
    rets = np.asarray(ev["return"])
    result = {"run_dir": str(run), **({} if args.run is None else {"run": args.run}), "which": args.which,
              "env_steps": step, "episodes": args.episodes,
              "seed": args.seed, "returns": rets.tolist(), "mean_return": row["eval/return"],
              "std_return": row["eval/return_std"]}
    if protocols:
        result["protocols"] = {n: {"returns": np.asarray(ev[f"{n}/return"]).tolist(),
                                   "mean_return": row[f"eval/{n}/return"], "std_return": row[f"eval/{n}/return_std"]}
                               for n in protocol_names(ev)}
    succ = ""
    if SUCCESS_KEY in row:
        result["successes"] = (np.asarray(ev["success"]) > 0).tolist()
        result["success_rate"] = row[SUCCESS_KEY]
        succ = f", success rate {row[SUCCESS_KEY]:.2f}"
    fwd = ""
    if "eval/forward" in row:   # locomotion: how far the episodes went (the standing-still check)
        result.update(lengths=np.asarray(ev["length"]).tolist(), forward=np.asarray(ev["forward"]).tolist())
        fwd = f", {row['eval/length']:.0f} steps and {row['eval/forward']:.1f} m forward on average"
    print(f"{cfg.env} {args.which} policy (env step {step}): return {rets.mean():.1f} ± {rets.std():.1f}{succ} "
          f"over {args.episodes} episodes{fwd}")
    print("returns: " + " ".join(f"{r:.1f}" for r in rets))
    for n, res in result.get("protocols", {}).items():
        print(f"  {n}: return {res['mean_return']:.1f} ± {res['std_return']:.1f} (same reset keys)")
    if expert_score:
        result.update(relative_reward=row[BLIND_KEY], tdil_return=row["eval/tdil_return"],
                      expert_score=expert_score)
        print(f"relative reward: {row[BLIND_KEY]:.3f} (agent {row['eval/tdil_return']:.1f} / "
              f"expert {expert_score:.1f})")
    if args.video:
        if getattr(getattr(env, "sys", None), "mj_model", None) is None:
            raise cli.UsageError(f"--video: {cfg.env} has no MuJoCo model to render; use an MJX env")
        from tdil_jax.io.video import render_frames, video_stride, write_mp4
        q, qd, r, _ = rollout_sim_states(env, sac.act_deterministic, params["actor"],
                                         jax.random.PRNGKey(args.seed), cfg.episode_length)
        stride, fps = video_stride(env.dt)
        frames = render_frames(env, q[::stride], qd[::stride], args.height, args.width)
        write_mp4(args.video, frames, fps)
        result["video"] = args.video
        print(f"video: {args.video} ({len(frames)} frames, {fps:.0f} fps, return {float(np.sum(r)):.1f})")
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
