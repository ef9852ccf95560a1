"""Multi-step expert proximity in the grid world, where every answer is exact (issue 20).

Four parts, each written into OUT/results.json (card, commit, command, config, numbers):

  accuracy  uniform starts (the paper's p0): TDIL and multi-step TDIL (k in {1, 2, 4}, one
            network with a head per k) x seeds; each head D^(k) against the exact <= k-step
            reachability on all 10^4 ordered cell pairs; the same with one network per k;
            reward maps R^(k) (learned and exact) -> reward_maps_multistep.png.
  payoff    starts only on cells >= 3 moves from every expert state (the one-step reward is
            zero on every first move): greedy success from those starts during training,
            TDIL vs multi-step TDIL (and + BC) -> success_far_starts.png; env steps to 90 %
            and 100 % success per seed.
  payoff_exact  the same with the rewards from the exact D* and D^(k)* (the learned D's
            still train, unused): does the multi-step reward pay off when D is perfect?
  hard      is the reversed pair (s_{t+i}, s_t) still a negative for k > 1? Exact: the share
            of the agents' own k-step pairs whose reversal is <= k-reachable (a false
            negative), the same in a 1-D world with momentum, and D^(k) trained with and
            without hard negatives.
  net       one network with K heads vs K networks, trained alone on random-walk pairs.

    python bench/multistep_gridworld.py --out bench/results/multistep_gridworld
    python bench/multistep_gridworld.py --out /tmp/ms --seeds 2 --payoff-seeds 2 --iterations 200 --quick
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.agent import buffer as buffer_lib  # noqa: E402
from tdil_jax import gridworld as A  # noqa: E402
from tdil_jax.gridworld import analysis  # noqa: E402
from tdil_jax.gridworld import plots  # noqa: E402
from tdil_jax.gridworld.env import (GridConfig, GridWorld, distances_to, reachability_within,  # noqa: E402
                                    within_k_steps)

KS = (1, 2, 4)


def far_cells(cfg: GridConfig, min_moves: int = 3) -> tuple:
    """Cells from which every first move earns zero exact one-step reward: >= min_moves
    moves from every expert state (R^(1)(s') > 0 needs s' within one move of one)."""
    demo = GridWorld(cfg).expert_demo()
    d = distances_to(cfg, np.unique(np.concatenate([demo.cells, demo.next_cells])))
    return tuple(cfg.cell(i) for i in np.flatnonzero(d >= min_moves))


def exact_maps(cfg: GridConfig, weights) -> dict:
    """R^(k)(s') = sum_j 1[s^e_j <= k-reachable from s'] and the exact R_tot, per cell."""
    nxt = GridWorld(cfg).expert_demo().next_cells
    maps = {f"k={k}": reachability_within(cfg, k)[:, nxt].sum(axis=1).astype(float) for k in KS}
    maps["R_tot"] = sum(w * maps[f"k={k}"] for w, k in zip(weights, KS))
    return maps


def mean_std(xs) -> dict:
    xs = np.asarray(xs, float)
    return {"mean": float(xs.mean()), "std": float(xs.std()), "min": float(xs.min()), "n": int(xs.size)}


def reversal_false_negatives(cfg: GridConfig, buf, n: int = 20000, seed: int = 0) -> dict:
    """Of the k-step positives (s_t, s_{t+i}) drawn from a buffer, the share whose reversal
    (s_{t+i}, s_t) is <= k-reachable: a hard negative that is really a positive."""
    out = {}
    for k in KS:
        p = jax.device_get(buffer_lib.sample_k_step(buf, jax.random.PRNGKey(seed + k), n, k))
        s, e = p.obs[:, 0].astype(int), p.next_obs[:, 0].astype(int)
        reach = reachability_within(cfg, k)
        moved = s != e
        out[f"k={k}"] = {"reversal_reachable": float(reach[e, s].mean()),
                         "reversal_reachable_moved_pairs": float(reach[e[moved], s[moved]].mean())}
    return out


def momentum_chain(length: int = 10, ks=tuple(range(1, 9))) -> dict:
    """A 1-D world with momentum (x in 0..L-1, v in {-1, 0, 1}; the action changes v by -1, 0
    or +1, then x moves by v; walls stop v): the share of <= k-reachable pairs (s != s')
    whose reversal is not <= k-reachable, i.e. a correct hard negative, for each k."""
    states = [(x, v) for x in range(length) for v in (-1, 0, 1)]
    index = {s: i for i, s in enumerate(states)}
    step = np.zeros((len(states), len(states)), bool)
    for (x, v), i in index.items():
        for a in (-1, 0, 1):
            v2 = int(np.clip(v + a, -1, 1))
            x2 = x + v2
            if not 0 <= x2 < length:
                x2, v2 = x, 0
            step[i, index[(x2, v2)]] = True
    out = {}
    for k in ks:
        r = within_k_steps(step, k)
        pos = r & ~np.eye(len(states), dtype=bool)
        out[f"k={k}"] = float((~r.T)[pos].mean())
    return out


def steps_to(curve, level, env_steps):
    hit = np.flatnonzero(curve >= level)
    return None if hit.size == 0 else int(env_steps[hit[0]])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, default=5, help="seeds of the accuracy part")
    p.add_argument("--payoff-seeds", type=int, default=8, help="seeds of the payoff part")
    p.add_argument("--iterations", type=int, default=1200)
    p.add_argument("--hidden", default="256", help="hidden layers of D^(k) (comma separated)")
    p.add_argument("--parts", default="accuracy,payoff,payoff_exact,hard,net")
    p.add_argument("--quick", action="store_true", help="tiny sizes: a dry run of the code path")
    args = p.parse_args()
    t_start = time.time()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = args.parts.split(",")
    hidden = tuple(int(h) for h in args.hidden.split(","))
    grid = GridConfig()
    base = A.AgentConfig(seeds=args.seeds, iterations=args.iterations, multistep_ks=KS,
                         multistep_hidden_sizes=hidden)
    if args.quick:
        base = dataclasses.replace(base, chunk_iterations=min(100, args.iterations), warmup_iterations=50,
                                   buffer_size=4000)
    weights = base.effective_multistep_weights
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True,
                                cwd=Path(__file__).parent).stdout.strip())
    rec = {"card": f"cpu ({platform.processor() or platform.machine()}, 2 cores)", "commit": commit,
           "dirty_tree": dirty, "command": " ".join(["python"] + sys.argv), "jax": jax.__version__,
           "ks": KS, "weights": list(weights), "agent": dataclasses.asdict(base), "figures": [], "parts": {}}

    def save():
        rec["wall_clock_s"] = round(time.time() - t_start, 1)
        (out / "results.json").write_text(json.dumps(rec, indent=1))

    buffers = []   # (name, buffer) of trained runs, for the reversal count
    if "accuracy" in parts:
        t0 = time.time()
        res_parts = {}
        for net in ("heads", "separate"):
            cfg = dataclasses.replace(base, methods=("tdil", "tdil_ms"), multistep_separate=net == "separate")
            trainer = A.make_trainer(grid, cfg)
            result = A.train_methods(trainer, log=print)
            per = {}
            for m in cfg.methods:
                seeds = [analysis.multistep_accuracy(trainer, A.select(result, m, s).disc.ms_params) for s in range(cfg.seeds)]
                per[m] = {k: {q: mean_std([sd[k][q] for sd in seeds]) for q in seeds[0][k]} for k in seeds[0]}
                per[m]["per_seed"] = seeds
                per[m]["one_step_D_all_pairs"] = mean_std(
                    [analysis.td_accuracy(trainer, A.select(result, m, s).disc.td_params)["all_pairs"] for s in range(cfg.seeds)])
                per[m]["final_steps_to_goal_from_(0,0)"] = [analysis.greedy_steps(trainer, A.select(result, m, s).sac.actor_params)
                                                           for s in range(cfg.seeds)]
            res_parts[net] = per
            print(net, json.dumps({m: {k: v["all_pairs"]["mean"] for k, v in per[m].items() if k.startswith("k=")}
                                   for m in per}), flush=True)
            if net == "heads":
                st = A.select(result, "tdil_ms", 0)
                maps = trainer.reward_maps(st)
                learned = {f"k={k}": maps[f"tdil_k{k}"] for k in KS}
                learned["R_tot"] = maps["tdil_ms"]
                f = plots.plot_multistep_maps(grid, learned, exact_maps(grid, weights), trainer.env.expert_demo(),
                                              out / "reward_maps_multistep.png")
                rec["figures"].append(f.name)
                buffers.append(("uniform starts", result.state.buffer))
        rec["parts"]["accuracy"] = {"uniform_starts": res_parts, "wall_s": round(time.time() - t0, 1),
                                    "params": {"heads": hidden, "separate": hidden}}
        save()

    for part in ("payoff", "payoff_exact"):
        if part not in parts:
            continue
        t0 = time.time()
        starts = far_cells(grid)
        far = dataclasses.replace(grid, start_cells=starts)
        cfg = dataclasses.replace(base, methods=("tdil", "tdil_ms", "tdil_bc", "tdil_ms_bc"), seeds=args.payoff_seeds,
                                  exact_rewards=part == "payoff_exact")
        trainer = A.make_trainer(far, cfg)
        result = A.train_methods(trainer, log=print)
        steps = np.asarray(result.metrics["steps_from_starts"])          # [M, S, T, starts]
        success = (steps < far.horizon).mean(axis=-1)                     # [M, S, T]
        env_steps = (cfg.warmup_iterations + np.arange(1, cfg.iterations + 1)) * cfg.num_envs
        curves = {m: success[i] for i, m in enumerate(cfg.methods)}
        which = "exact D* rewards" if cfg.exact_rewards else "learned D_hat rewards"
        f = plots.plot_success_curves(curves, env_steps, out / f"success_far_starts{'_exact' * cfg.exact_rewards}.png",
                                      f"{which}: greedy success from the {len(starts)} cells >= 3 moves from the "
                                      f"demo (mean +- std, {cfg.seeds} seeds)")
        rec["figures"].append(f.name)
        table = {}
        for m, c in curves.items():
            table[m] = {"env_steps_to_90pct": [steps_to(ci, 0.9, env_steps) for ci in c],
                        "env_steps_to_100pct": [steps_to(ci, 1.0, env_steps) for ci in c],
                        "mean_success_over_run": mean_std(c.mean(axis=1)),
                        "final_success": mean_std(c[:, -1]),
                        "final_mean_steps_from_starts": mean_std(steps[cfg.methods.index(m)][:, -1].mean(-1))}
        rec["parts"][part] = {"start_cells": [list(c) for c in starts], "table": table,
                              "curve_env_steps": env_steps[::10].tolist(),
                              "curves_every_10th": {m: np.round(c[:, ::10], 4).tolist() for m, c in curves.items()},
                              "wall_s": round(time.time() - t0, 1)}
        print(json.dumps(table, indent=1), flush=True)
        if not cfg.exact_rewards:
            buffers.append(("far starts", result.state.buffer))
        save()

    if "hard" in parts:
        t0 = time.time()
        counts = {}
        for name, buf in buffers:
            one = jax.tree_util.tree_map(lambda x: x[0, 0], buf)          # method 0, seed 0
            counts[name] = reversal_false_negatives(grid, one)
        abl = {}
        for hard in (False, True):
            c = dataclasses.replace(base, hard_negatives=hard)
            abl[f"hard_negatives={hard}"] = analysis.multistep_ablation(grid, c, steps=base.iterations, seeds=2)
        rec["parts"]["hard"] = {"reversal_reachable_in_agent_buffers": counts,
                                "momentum_chain_correct_hard_negatives": momentum_chain(),
                                "random_walk_d_accuracy": abl, "wall_s": round(time.time() - t0, 1)}
        print(json.dumps(rec["parts"]["hard"], indent=1), flush=True)
        save()

    if "net" in parts:
        t0 = time.time()
        nets = {}
        for name, sep, h in (("heads", False, hidden), ("separate", True, hidden), ("separate_64", True, (64,)),
                             ("heads_64", False, (64,))):
            c = dataclasses.replace(base, multistep_separate=sep, multistep_hidden_sizes=h)
            init, _ = A.multistep_network(c)
            n_params = sum(x.size for x in jax.tree_util.tree_leaves(
                jax.eval_shape(init, jax.random.key(0, impl="rbg"), jnp.zeros((1, grid.num_cells)))))
            nets[name] = {"hidden": list(h), "params": int(n_params),
                          "accuracy": analysis.multistep_ablation(grid, c, steps=base.iterations, seeds=2)}
        rec["parts"]["net"] = {"random_walk": nets, "wall_s": round(time.time() - t0, 1)}
        print(json.dumps(nets, indent=1), flush=True)
        save()
    save()
    print(f"wrote {out / 'results.json'} in {time.time() - t_start:.0f}s")


if __name__ == "__main__":
    main()
