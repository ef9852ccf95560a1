"""`python -m tdil_jax.gridworld [--out DIR]`: trains every method on the default grid and
writes the paper's Fig. 1-2 and the "expert proximity" figure as PNGs plus summary.json."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    t0 = time.perf_counter()
    p = argparse.ArgumentParser(prog="python -m tdil_jax.gridworld", description=__doc__)
    p.add_argument("--out", default="runs/gridworld", help="output directory (default: %(default)s)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per method (default: AgentConfig)")
    p.add_argument("--iterations", type=int, default=None,
                   help="train_steps per run, a multiple of the chunk length (default: AgentConfig)")
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--no-ablation", action="store_true",
                   help="skip the hard-negative / alpha ablation of D on random transitions")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)

    import jax
    import numpy as np

    from tdil_jax import gridworld
    from tdil_jax.gridworld import analysis
    from tdil_jax.gridworld import plots
    from tdil_jax.gridworld.layout import GridConfig

    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    grid_cfg = GridConfig()
    kw = {"seed": args.seed}
    if args.seeds is not None:
        kw["seeds"] = args.seeds
    if args.iterations is not None:
        kw["iterations"] = args.iterations
    try:
        cfg = gridworld.AgentConfig(**kw)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    trainer = gridworld.make_trainer(grid_cfg, cfg)
    log(f"training {', '.join(cfg.methods)} x {cfg.seeds} seeds, {cfg.iterations} iterations "
        f"of {cfg.num_envs} env steps ({jax.devices()[0].platform})")
    result = gridworld.train_methods(trainer, log=log)
    summary = analysis.summarize(trainer, result)
    summary["timing_s"] = {"train_incl_compile": round(result.wall_s, 2)}

    if not args.no_ablation:
        t = time.perf_counter()
        summary["td_ablation_uniform_random_transitions"] = analysis.td_ablation(grid_cfg, cfg)
        summary["timing_s"]["td_ablation"] = round(time.perf_counter() - t, 2)

    # Figures ------------------------------------------------------------------------------
    t = time.perf_counter()
    demo = trainer.env.expert_demo()
    tdil_state = gridworld.select(result, "tdil", 0) if "tdil" in cfg.methods else None
    files = [plots.plot_environment(grid_cfg, demo, out / "environment.png")]
    if tdil_state is not None and "irl" in cfg.methods:
        maps = {"irl": trainer.reward_maps(gridworld.select(result, "irl", 0))["irl"],
                "l2": trainer.l2_map, "tdil": trainer.reward_maps(tdil_state)["tdil"]}
        files.append(plots.plot_reward_maps(grid_cfg, maps, demo, out / "reward_maps.png"))
    policies, trajectories, steps = {}, {}, {}
    for name in cfg.methods:
        st = gridworld.select(result, name, 0)
        probs = trainer.policy_probs(st.sac.actor_params)
        policies[name] = np.asarray(probs)
        cells, n = trainer.env.greedy_rollout(jax.numpy.argmax(probs, axis=-1))
        cells = np.asarray(cells)
        trajectories[name] = cells[: int(n) + 1]
        steps[name] = int(n)
    files.append(plots.plot_policies(grid_cfg, policies, trajectories, steps, out / "policies.png"))
    iters = np.arange(1, cfg.iterations + 1)
    env_steps = (cfg.warmup_iterations + iters) * cfg.num_envs
    curves = {n: result.metrics["steps_to_goal"][i] for i, n in enumerate(cfg.methods)}
    files.append(plots.plot_steps_curves(curves, env_steps, grid_cfg.horizon,
                                         summary["shortest_path_from_start"], out / "steps_to_goal.png"))
    if tdil_state is not None:
        acc = summary["methods"]["tdil"]["seeds"][0]["td_accuracy"]
        files.append(plots.plot_proximity(grid_cfg, demo, trainer.td_probs(tdil_state.disc.td_params),
                                          out / "expert_proximity.png", acc))
    summary["timing_s"]["figures"] = round(time.perf_counter() - t, 2)
    summary["timing_s"]["total_in_process"] = round(time.perf_counter() - t0, 2)

    summary["grid"] = {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in dataclasses.asdict(grid_cfg).items()}
    summary["agent"] = dataclasses.asdict(cfg)
    summary["curves_steps_to_goal"] = {n: np.asarray(c).astype(int).tolist() for n, c in curves.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    files.append(out / "summary.json")

    m = summary["methods"]
    log("final greedy steps from the start: " + "  ".join(
        f"{n}={m[n]['final_steps_to_goal']}" for n in cfg.methods))
    if "tdil" in m:
        acc = m["tdil"]["seeds"][0]["td_accuracy"]
        r = m["tdil"]["reward_tdil_proximity_vs_behind_wall"]
        log(f"TDIL's D vs exact reachability: all pairs {acc['all_pairs']:.4f}, expert-proximity "
            f"pairs {acc['expert_proximity']:.4f}; R_TDIL one move from the path "
            f"{r['proximity']:.3f} vs behind a wall {r['behind_wall']:.3f}")
    log(f"wrote {', '.join(str(f) for f in files)} in {time.perf_counter() - t0:.1f}s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
