"""Measurements of trained grid-world runs against the exact answers of `layout` (docs/GRIDWORLD.md).

Greedy steps and success from the start cells, the learned D's accuracy against exact
(<= k-step) reachability, the reward contrast between cells one move from the expert path
and cells behind a wall, D trained alone on random data (`td_ablation`,
`multistep_ablation`), and `summarize`, the numbers of the CLI's summary.json.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.agent import discriminator as disc_lib
from tdil_jax.gridworld import layout
from tdil_jax.gridworld.config import AgentConfig
from tdil_jax.gridworld.env import GridWorld
from tdil_jax.gridworld.layout import NUM_ACTIONS, GridConfig, proximity_sets, reachability
from tdil_jax.gridworld.networks import multistep_network
from tdil_jax.gridworld.runner import RunResult, select
from tdil_jax.gridworld.state import GridTrainer
from tdil_jax.agent.networks import PairDiscriminator
from tdil_jax.agent.sac import adam, grad_step


def greedy_steps(trainer: GridTrainer, actor_params, start=None) -> int:
    """Steps of the greedy (argmax) policy from `start` (default bottom-left) to the goal."""
    greedy = jnp.argmax(trainer.policy_probs(actor_params), axis=-1)
    return int(trainer.env.greedy_rollout(greedy, start)[1])


def td_accuracy(trainer: GridTrainer, td_params) -> dict[str, float]:
    """Accuracy (threshold 0.5) of D(s_i, s_j) against the exact one-step reachability.

    `all_pairs`: every ordered cell pair; `expert_proximity`: the pairs (s, s^e) of any cell
    s and an expert state s^e (s^e_0 included), the pairs that decide expert proximity;
    plus the accuracies on the reachable and unreachable pairs alone."""
    reach = reachability(trainer.env.cfg)
    pred = np.asarray(trainer.td_probs(td_params)) > 0.5
    demo = trainer.env.expert_demo()
    expert_cells = np.unique(np.concatenate([demo.cells, demo.next_cells]))
    ok = pred == reach
    return {"all_pairs": float(ok.mean()),
            "expert_proximity": float(ok[:, expert_cells].mean()),
            "reachable_pairs": float(ok[reach].mean()),
            "unreachable_pairs": float(ok[~reach].mean())}


def multistep_accuracy(trainer: GridTrainer, ms_params) -> dict[str, dict[str, float]]:
    """Accuracy (threshold 0.5) of each head D^(k) against the exact <= k-step reachability,
    on every ordered cell pair, and on the reachable / unreachable pairs alone."""
    probs = np.asarray(trainer.ms_probs(ms_params)) > 0.5                     # [K, C, C]
    out = {}
    for pred, k in zip(probs, trainer.agent_cfg.multistep_ks):
        reach = layout.reachability_within(trainer.env.cfg, k)
        ok = pred == reach
        out[f"k={k}"] = {"all_pairs": float(ok.mean()), "reachable_pairs": float(ok[reach].mean()),
                         "unreachable_pairs": float(ok[~reach].mean())}
    return out


def reward_contrast(trainer: GridTrainer, r_map) -> dict[str, float]:
    """Mean reward of arriving in cells one move from the expert path (`proximity`) and in
    cells beside the path but behind a wall (`behind_wall`), from a per-cell map [C]."""
    sets = proximity_sets(trainer.env.cfg, trainer.env.expert_demo().path_cells)
    r = np.asarray(r_map, float)
    return {"proximity": float(r[sets["proximity"]].mean()),
            "behind_wall": float(r[sets["behind_wall"]].mean())}


def greedy_success(trainer: GridTrainer, actor_params) -> float:
    """Fraction of start cells from which the greedy policy reaches the goal within the horizon."""
    env = trainer.env
    greedy = jnp.argmax(trainer.policy_probs(actor_params), axis=-1)
    steps = jax.vmap(lambda s: env.greedy_rollout(greedy, s)[1])(jnp.arange(env.num_cells))
    return float(jnp.mean(steps < env.cfg.horizon))


def td_ablation(grid_cfg: GridConfig, cfg: AgentConfig, alphas=(0.9, 0.99), steps: int = 600,
                seed: int = 0) -> dict[str, float]:
    """D trained on uniform random transitions (every (cell, move) equally likely), with and
    without hard negatives, for several alpha: accuracy on all cell pairs after `steps`.

    Shows why the grid runs use `hard_negatives=False`: reversed moves are valid moves here."""
    env = GridWorld(grid_cfg)
    reach = jnp.asarray(reachability(grid_cfg))
    all_obs = env.all_obs()
    net, opt = PairDiscriminator(cfg.disc_hidden_sizes), adam(cfg.disc_lr)
    logit = lambda p, x, y: net.apply(p, x, y)
    out = {}
    for hard in (False, True):
        def run(alpha, key):
            k_init, k_data = jax.random.split(key)
            params = net.init(k_init, all_obs[:1], all_obs[:1])

            def step(carry, k):
                params, opt_state = carry
                k_cell, k_move = jax.random.split(k)
                cell = jax.random.randint(k_cell, (cfg.batch_size,), 0, env.num_cells)
                move = jax.random.randint(k_move, (cfg.batch_size,), 0, NUM_ACTIONS)
                obs, nxt = env.observe(cell), env.observe(env.move(cell, move))
                params, opt_state, _, _ = grad_step(
                    lambda p: disc_lib.td_loss(logit, p, obs, nxt, alpha, hard), params, opt_state, opt)
                return (params, opt_state), None

            (params, _), _ = jax.lax.scan(step, (params, opt.init(params)),
                                          jax.random.split(k_data, steps))
            probs = jax.vmap(lambda x: jax.nn.sigmoid(logit(
                params, jnp.broadcast_to(x, all_obs.shape), all_obs)))(all_obs)
            return jnp.mean((probs > 0.5) == reach), jnp.mean(((probs > 0.5) == reach)[reach])

        accs, acc_reach = jax.jit(jax.vmap(run, in_axes=(0, None)))(
            jnp.asarray(alphas, jnp.float32), jax.random.key(seed))
        for a, acc, ar in zip(alphas, np.asarray(accs), np.asarray(acc_reach)):
            tag = f"alpha={a}, hard_negatives={hard}"
            out[tag] = {"all_pairs": float(acc), "reachable_pairs": float(ar)}
    return out


def random_walk_pairs(env: GridWorld, key, batch_size: int, k: int):
    """k-step positives of a uniform random policy from uniform cells: (s_0, s_i) with i
    uniform in 1..k, cell indices [B] each (the data of `multistep_ablation`)."""
    k_cell, k_i, k_moves = jax.random.split(key, 3)
    start = jax.random.randint(k_cell, (batch_size,), 0, env.num_cells)
    steps = jax.random.randint(k_i, (batch_size,), 1, k + 1)
    moves = jax.random.randint(k_moves, (k, batch_size), 0, NUM_ACTIONS)
    cell = start
    for j in range(k):
        cell = jnp.where(j < steps, env.move(cell, moves[j]), cell)
    return start, cell


def multistep_ablation(grid_cfg: GridConfig, cfg: AgentConfig, steps: int = 1200, seeds: int = 2,
                       seed: int = 0) -> dict:
    """D^(k) (the `multistep_*` fields of `cfg`) trained alone on uniform random-walk k-step
    pairs (`random_walk_pairs`), `seeds` seeds: accuracy of each head against the exact
    <= k-step reachability (all pairs, reachable, unreachable). Separates what the network
    and loss can learn from what an agent's data shows it."""
    env = GridWorld(grid_cfg)
    ks = tuple(cfg.multistep_ks)
    init, logit = multistep_network(cfg)
    opt = adam(cfg.disc_lr)
    all_obs = env.all_obs()
    exact = jnp.stack([jnp.asarray(layout.reachability_within(grid_cfg, k)) for k in ks])   # [K, C, C]

    def run(key):
        k_init, k_data = jax.random.split(key)
        params = init(k_init, all_obs[:1])

        def step(carry, k_step):
            params, opt_state = carry
            pairs = [tuple(env.observe(c) for c in random_walk_pairs(env, kk, cfg.batch_size, k))
                     for kk, k in zip(jax.random.split(k_step, len(ks)), ks)]
            params, opt_state, _, _ = grad_step(
                lambda p: disc_lib.multistep_td_loss(logit, p, pairs, ks, cfg.alpha_pos, cfg.hard_negatives),
                params, opt_state, opt)
            return (params, opt_state), None

        (params, _), _ = jax.lax.scan(step, (params, opt.init(params)), jax.random.split(k_data, steps))
        logits = jax.vmap(lambda x: logit(params, jnp.broadcast_to(x, all_obs.shape), all_obs))(all_obs)
        ok = (jnp.moveaxis(logits, -1, 0) > 0) == exact                                # [K, C, C]
        n_reach = jnp.sum(exact, axis=(1, 2))
        return (jnp.mean(ok, axis=(1, 2)), jnp.sum(ok & exact, axis=(1, 2)) / n_reach,
                jnp.sum(ok & ~exact, axis=(1, 2)) / (exact[0].size - n_reach))

    acc = jax.device_get(jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(seed, impl="rbg"), seeds)))
    return {f"k={k}": {name: np.asarray(a)[:, i].tolist() for name, a in
                       zip(("all_pairs", "reachable_pairs", "unreachable_pairs"), acc)}
            for i, k in enumerate(ks)}


def summarize(trainer: GridTrainer, result: RunResult) -> dict:
    """The measured numbers of a run, as plain Python (the CLI's summary.json)."""
    cfg, env = trainer.agent_cfg, trainer.env
    H = env.cfg.horizon
    curves = result.metrics["steps_to_goal"]                              # [M, S, T]
    out = {"methods": {}, "shortest_path_from_start": int(len(
        layout.shortest_path(env.cfg, env.cfg.eval_start)[1]))}
    for mi, name in enumerate(result.methods):
        per_seed = []
        for s in range(cfg.seeds):
            st = select(result, name, s)
            c = curves[mi, s]
            arrived = np.flatnonzero(c < H)
            per_seed.append({
                "final_steps_to_goal": greedy_steps(trainer, st.sac.actor_params),
                "first_arrival_iteration": int(arrived[0]) + 1 if arrived.size else None,
                "mean_steps_last_10pct": float(c[-max(1, len(c) // 10):].mean()),
                "greedy_success_all_starts": greedy_success(trainer, st.sac.actor_params),
                "td_accuracy": td_accuracy(trainer, st.disc.td_params),
                "td_target_accuracy": td_accuracy(trainer, st.disc.td_target_params),
                "alpha": float(jnp.exp(st.sac.log_alpha)),
            })
        maps = trainer.reward_maps(select(result, name, 0))
        out["methods"][name] = {
            "seeds": per_seed,
            "final_steps_to_goal": [p["final_steps_to_goal"] for p in per_seed],
            "reward_tdil_proximity_vs_behind_wall": reward_contrast(trainer, maps["tdil"]),
        }
    out["reward_l2_proximity_vs_behind_wall"] = reward_contrast(trainer, trainer.l2_map)
    return out
