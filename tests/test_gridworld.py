"""The motivating grid world (paper §3): dynamics, exact reachability, and trained measurements.

The trained tests share one vmapped run of L2, TDIL and multi-step TDIL (module fixture;
k in {1, 2}, whose D^(k) every run trains) with the CLI's settings and base seed, one seed
each; they measure, they do not mock. (The multi-step network adds a key split, and a
vmapped batch's floating-point results depend on its size, so the numbers are close to the
CLI's 6 x 2 run, not bit-identical.)
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax import gridworld as A
from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.gridworld.env import (GridConfig, GridWorld, distances_to, distances_to_goal, proximity_sets,
                                    reachability, reachability_within, shortest_path, transition_table)

import reference_gridworld as ref

UP, RIGHT, DOWN, LEFT = range(4)


def test_walls_block_the_moves_they_should():
    cfg = GridConfig()
    env = GridWorld(cfg)
    i = cfg.index
    cases = [  # (cell, action, expected next cell)
        ((0, 2), UP, (0, 2)), ((0, 3), DOWN, (0, 3)),     # wall under the path's first leg
        ((5, 2), RIGHT, (5, 2)), ((6, 2), LEFT, (6, 2)),  # the pocket's east wall
        ((7, 5), RIGHT, (7, 5)), ((8, 5), LEFT, (8, 5)),  # west of the northward leg
        ((8, 9), DOWN, (8, 9)), ((7, 8), RIGHT, (7, 8)),  # the goal's pocket
        ((0, 0), LEFT, (0, 0)), ((0, 0), DOWN, (0, 0)),   # grid edges
        ((6, 2), UP, (6, 3)), ((8, 7), UP, (8, 8)),       # open moves
        ((7, 7), RIGHT, (8, 7)), ((3, 1), UP, (3, 2)),
    ]
    cells = jnp.asarray([i(c) for c, _, _ in cases])
    acts = jnp.asarray([a for _, a, _ in cases])
    got = np.asarray(jax.jit(jax.vmap(env.move))(cells, acts))
    np.testing.assert_array_equal(got, [i(n) for _, _, n in cases])
    # the goal is absorbing
    assert set(transition_table(cfg)[i(cfg.goal)]) == {i(cfg.goal)}


def test_exact_reachability_on_a_hand_checked_2x2():
    # cells 0=(0,0) 1=(1,0) 2=(0,1) 3=(1,1); a wall between (0,0) and (1,0); goal (1,1)
    cfg = GridConfig(width=2, height=2, goal=(1, 1), expert_start=(0, 0), eval_start=(0, 0),
                     walls=(((0, 0), (1, 0)),), horizon=5)
    want = np.zeros((4, 4), bool)
    for i, js in {0: [0, 2], 1: [1, 3], 2: [0, 2, 3], 3: [3]}.items():
        want[i, js] = True
    np.testing.assert_array_equal(reachability(cfg), want)
    free = dataclasses.replace(cfg, absorbing_goal=False)
    want[3, [1, 2]] = True              # from a non-absorbing goal: down, left, or bump
    np.testing.assert_array_equal(reachability(free), want)
    assert shortest_path(cfg) == ([0, 2, 3], [UP, RIGHT])


def test_shortest_path_and_proximity_sets_of_the_default_layout():
    cfg = GridConfig()
    table, dist = transition_table(cfg), distances_to_goal(cfg)
    cells, actions = shortest_path(cfg)
    assert cells[0] == cfg.index(cfg.expert_start) and cells[-1] == cfg.index(cfg.goal)
    assert len(actions) == dist[cells[0]]
    assert all(table[c, a] == n for c, a, n in zip(cells, actions, cells[1:]))
    assert len(shortest_path(cfg, cfg.eval_start)[1]) == 16
    sets = proximity_sets(cfg, cells)
    reach = reachability(cfg)
    assert sets["behind_wall"].size >= 8 and sets["proximity"].size >= 8
    assert not reach[np.ix_(sets["behind_wall"], cells)].any()
    assert reach[np.ix_(sets["proximity"], cells)].any(axis=1).all()
    demo = GridWorld(cfg).expert_demo()
    assert len(demo.cells) == cfg.horizon and (demo.next_cells == table[demo.cells, demo.actions]).all()


def test_step_is_jittable_keeps_the_true_next_obs_and_truncates():
    cfg = GridConfig(horizon=3)
    env = GridWorld(cfg)
    goal, below = cfg.index(cfg.goal), cfg.index((8, 7))
    state = env.reset(jax.random.key(0), (2,)).replace(cell=jnp.asarray([below, 0]))
    step = jax.jit(env.step)
    state, tr = step(state, jnp.asarray([UP, LEFT]), jax.random.key(1))  # into the goal; a bump
    assert env.cell_of(tr.next_obs).tolist() == [goal, 0] and tr.reward.tolist() == [1.0, 0.0]
    assert not tr.truncated.any() and not tr.terminated.any()
    state, tr = step(state, jnp.asarray([LEFT, UP]), jax.random.key(2))   # from the goal: stays
    assert env.cell_of(tr.next_obs).tolist() == [goal, 10] and tr.truncated.tolist() == [True, False]
    state, tr = step(state, jnp.asarray([UP, UP]), jax.random.key(3))
    assert int(env.cell_of(tr.next_obs)[1]) == 20                       # the true s', not the reset
    assert bool(tr.truncated[1]) and int(state.t[1]) == 0               # horizon reached


def test_config_validation():
    with pytest.raises(ValueError, match="4-adjacent"):
        GridConfig(walls=(((0, 0), (2, 0)),))
    with pytest.raises(ValueError, match="outside"):
        GridConfig(goal=(10, 3))
    with pytest.raises(ValueError, match="unknown methods"):
        A.AgentConfig(methods=("gail",))


# Trained measurements (shared) ---------------------------------------------------------
@pytest.fixture(scope="module")
def trained():
    trainer = A.make_trainer(GridConfig(), A.AgentConfig(methods=("l2", "tdil", "tdil_ms"), seeds=1,
                                                         multistep_ks=(1, 2)))
    return trainer, A.train_methods(trainer)


def test_learned_d_matches_exact_reachability(trained):
    trainer, result = trained
    acc = A.td_accuracy(trainer, A.select(result, "tdil").disc.td_params)
    print("TDIL D accuracy vs exact reachability:", acc)
    assert acc["all_pairs"] >= 0.98
    # the pairs (s, s^e): measured 0.971-1.0 over 6 seeds, so a looser bar than all pairs
    assert acc["expert_proximity"] >= 0.95


def test_tdil_reward_is_higher_one_move_from_the_path_than_behind_a_wall(trained):
    trainer, result = trained
    r_map = trainer.reward_maps(A.select(result, "tdil"))["tdil"]
    r = A.reward_contrast(trainer, r_map)
    print("R_TDIL one move from the path vs behind a wall:", r)
    assert r["proximity"] > r["behind_wall"] + 0.5
    # the geometric reward cannot tell the two sets apart
    l2 = A.reward_contrast(trainer, trainer.l2_map)
    assert l2["proximity"] == pytest.approx(l2["behind_wall"])


def test_tdil_reaches_the_goal_in_fewer_steps_than_l2(trained):
    trainer, result = trained
    steps = {m: A.greedy_steps(trainer, A.select(result, m).sac.actor_params) for m in ("tdil", "l2")}
    print("greedy steps from the bottom-left start:", steps)
    assert steps["tdil"] < steps["l2"]
    assert steps["tdil"] < trainer.env.cfg.horizon


def test_train_chunk_has_no_host_callbacks(trained):
    trainer, result = trained
    jaxpr = str(jax.make_jaxpr(trainer.train_chunk)(A.select(result, "tdil")))
    assert "callback" not in jaxpr


def test_training_matches_the_saved_reference(trained):
    """Restructures keep the grid world's training: bit for bit (every final-state leaf and
    metric curve against the digests saved from the code before them) on the platform the
    reference was made on; elsewhere the portable comparison of tests/reference_gridworld.py
    (the first iterations tight, the last ones' means loosely), which also holds here."""
    import platform_ref

    trainer, result = trained
    saved = json.loads(ref.REF_JSON.read_text())
    assert ref.as_dict(trainer.agent_cfg) == saved["agent"] and ref.as_dict(trainer.env.cfg) == saved["grid"], \
        "the fixture's configs differ from the reference's: rerun tests/reference_gridworld.py"
    exact = platform_ref.same_platform(saved.get("platform"))
    bad = ref.check(result, exact)
    how = "bit for bit" if exact else f"portably ({platform_ref.mismatch(saved.get('platform'))})"
    assert not bad, f"{len(bad)} differences from the reference, {how}: {bad[:5]}"
    if exact:
        assert not ref.check(result, exact=False)


# Multi-step expert proximity (docs/MULTISTEP.md) ----------------------------------------
def test_reachability_within_k_on_the_hand_checked_2x2():
    cfg = GridConfig(width=2, height=2, goal=(1, 1), expert_start=(0, 0), eval_start=(0, 0),
                     walls=(((0, 0), (1, 0)),), horizon=5)
    np.testing.assert_array_equal(reachability_within(cfg, 1), reachability(cfg))
    want = reachability(cfg).copy()
    want[0, 3] = True                   # (0,0) -> up -> right: the goal in two moves
    want[1, [1, 3]] = True              # (1,0): bump (stay) or up to the goal
    np.testing.assert_array_equal(reachability_within(cfg, 2), want)
    np.testing.assert_array_equal(reachability_within(cfg, 3), want)   # nothing new after 2
    big = GridConfig()
    r = [reachability_within(big, k) for k in (1, 2, 4)]
    assert np.all(r[0] <= r[1]) and np.all(r[1] <= r[2])              # monotone in k
    d = distances_to(big, [big.index(big.goal)])
    np.testing.assert_array_equal(r[2][:, big.index(big.goal)], (d >= 0) & (d <= 4))


def test_reversed_pairs_are_no_negatives_in_the_grid_at_any_k():
    """The hard-negative answer of docs/MULTISTEP.md, exactly: without the absorbing goal,
    every <= k-reachable pair's reversal is <= k-reachable too (every move can be undone),
    for every k; with it, only the pairs that enter the goal are correct negatives."""
    free = GridConfig(absorbing_goal=False)
    cfg = GridConfig()
    goal = cfg.index(cfg.goal)
    for k in (1, 2, 4):
        r = reachability_within(free, k)
        np.testing.assert_array_equal(r, r.T)
        ra = reachability_within(cfg, k)
        one_way = ra & ~ra.T
        assert one_way.any() and np.all(np.flatnonzero(one_way.any(axis=0)) == goal)


def test_start_cells_set_where_episodes_start():
    starts = ((0, 0), (1, 0), (0, 9))
    env = GridWorld(GridConfig(start_cells=starts))
    cells = np.asarray(env.reset(jax.random.PRNGKey(0), (500,)).cell)
    assert set(cells.tolist()) == {env.cfg.index(c) for c in starts}
    with pytest.raises(ValueError, match="start cell"):
        GridConfig(start_cells=((10, 0),))


def test_multistep_grid_run_logs_maps_and_exact_pairs(trained):
    trainer, result = trained
    m = result.metrics
    for k in ("ms/td/acc_pos", "ms/td/k2/acc_pos", "ms/td/k2/acc_easy", "ms/td/loss_all_k"):
        assert np.all(np.isfinite(m[k])), k
    st = A.select(result, "tdil_ms")
    maps = trainer.reward_maps(st)
    w = np.asarray(trainer.agent_cfg.effective_multistep_weights)
    per_k = np.stack([maps[f"tdil_k{k}"] for k in (1, 2)], -1)
    np.testing.assert_allclose(maps["tdil_ms"], per_k @ w, rtol=1e-5)
    assert trainer.ms_probs(st.disc.ms_params).shape == (2, 100, 100)
    acc = A.multistep_accuracy(trainer, st.disc.ms_params)
    print("multi-step D^(k) accuracy vs exact <= k reachability:", acc)
    assert acc["k=1"]["all_pairs"] > 0.9 and acc["k=2"]["all_pairs"] > 0.9
    # every k-step positive drawn from the agent's own buffer (across its auto-resets to
    # random cells) is exactly <= k-reachable
    for k in (2, 4):
        p = jax.device_get(jax.jit(buffer_lib.sample_k_step, static_argnums=(2, 3))(
            st.buffer, jax.random.PRNGKey(k), 4000, k))
        s, e = p.obs[:, 0].astype(int), p.next_obs[:, 0].astype(int)
        assert reachability_within(trainer.env.cfg, k)[s, e].all() and p.steps.max() == k
    with pytest.raises(ValueError, match="need multistep_ks"):
        A.AgentConfig(methods=("tdil_ms",))
