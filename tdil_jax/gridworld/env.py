"""The grid world as a pure-JAX environment: `GridWorld`'s `reset`/`step` jit and vmap.

The dynamics are a pure function of (cell, action) on device arrays built from the layout's
tables (`layout.py`). The goal is absorbing, so the task is a fixed-horizon MDP with no
terminal flag to bootstrap around. The expert demonstration (one episode) is a BFS shortest
path from `expert_start` to the goal, padded with the expert's stays in the absorbing goal
up to `horizon` steps: the demo is a whole episode of the fixed-horizon MDP, as a demo is in
the main trainer (docs/DESIGN.md "Environments").

The layout's names (`GridConfig`, `reachability`, `shortest_path`, ...) are importable from
here too, where the tests, notebooks and benchmarks import them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from tdil_jax.gridworld.layout import NUM_ACTIONS, GridConfig, cell_xy, shortest_path, transition_table
from tdil_jax.gridworld.layout import (distances_to, distances_to_goal, proximity_sets,  # noqa: F401 (re-exported)
                                       reachability, reachability_within, within_k_steps)
from tdil_jax.envs.types import Transition


@struct.dataclass
class GridState:
    cell: jax.Array   # [...] int32
    t: jax.Array      # [...] int32, steps taken in this episode


class ExpertDemo(NamedTuple):
    """The single demonstration as arrays (one row per transition, padded to the horizon)."""

    cells: np.ndarray        # [N] int  s^e_0..s^e_{N-1}
    actions: np.ndarray      # [N] int
    next_cells: np.ndarray   # [N] int  s^e_1..s^e_N
    path_cells: np.ndarray   # [L + 1] int, the BFS path itself (start .. goal)
    obs: np.ndarray          # [N, obs_size]
    action_onehot: np.ndarray  # [N, 4]
    next_obs: np.ndarray     # [N, obs_size]


class GridWorld:
    """Static tables of one layout plus pure, jit/vmap-able `reset`, `step` and `observe`."""

    def __init__(self, cfg: GridConfig = GridConfig()):
        self.cfg = cfg
        self.num_cells, self.obs_size = cfg.num_cells, cfg.obs_size
        self.goal = cfg.index(cfg.goal)
        self.eval_start = cfg.index(cfg.eval_start)
        self.table_np = transition_table(cfg)
        self.table = jnp.asarray(self.table_np)          # [C, 4]
        self.xy_np = cell_xy(cfg)
        self.xy = jnp.asarray(self.xy_np)                # [C, 2]
        self.start_cells = (jnp.asarray([cfg.index(c) for c in cfg.start_cells], jnp.int32)
                            if cfg.start_cells else None)

    def observe(self, cell):
        """Observation of cell indices [...] -> [..., obs_size] float32."""
        return jax.nn.one_hot(cell, self.num_cells, dtype=jnp.float32)

    def cell_of(self, obs):
        """Cell index of observations [..., obs_size] -> [...] int32."""
        return jnp.argmax(obs[..., : self.num_cells], axis=-1).astype(jnp.int32)

    def all_obs(self):
        """[C, obs_size]: the observation of every cell, in index order."""
        return self.observe(jnp.arange(self.num_cells))

    def move(self, cell, action):
        """Deterministic dynamics: the next cell of (cell, action), both int arrays [...]."""
        return self.table[cell, action]

    def reset(self, key, shape=()):
        """Uniform random start cells (the paper's uniform p0(s0)), or uniform over `start_cells`."""
        if self.start_cells is None:
            cell = jax.random.randint(key, shape, 0, self.num_cells, jnp.int32)
        else:
            cell = self.start_cells[jax.random.randint(key, shape, 0, self.start_cells.shape[0])]
        return GridState(cell=cell, t=jnp.zeros(shape, jnp.int32))

    def step(self, state: GridState, action, key):
        """One step of a batch of episodes with auto-reset.

        Returns (next_state, transition). The transition keeps the true next cell; the
        reward field is the ground truth (1 on entering the goal), which no learner reads.
        An episode is truncated after `horizon` steps or after one step taken from the goal
        (the absorbing goal then repeats itself: one such transition per visit is enough).
        Nothing is `terminated`: the goal is absorbing, so values bootstrap everywhere."""
        nxt = self.move(state.cell, action)
        t = state.t + 1
        truncated = (t >= self.cfg.horizon) | (state.cell == self.goal)
        reward = ((nxt == self.goal) & (state.cell != self.goal)).astype(jnp.float32)
        tr = Transition(obs=self.observe(state.cell),
                        action=jax.nn.one_hot(action, NUM_ACTIONS, dtype=jnp.float32),
                        reward=reward, next_obs=self.observe(nxt),
                        terminated=jnp.zeros_like(truncated), truncated=truncated)
        fresh = self.reset(key, state.cell.shape)
        next_state = GridState(cell=jnp.where(truncated, fresh.cell, nxt),
                               t=jnp.where(truncated, 0, t))
        return next_state, tr

    def greedy_rollout(self, actions, start=None):
        """Cells visited by the deterministic policy `actions` [C] from `start` for `horizon` steps.

        Returns (cells [horizon + 1], steps_to_goal): the first step at the goal, or the
        horizon when it never arrives (paper Fig. 2's "steps per episode", limit 50)."""
        start = self.eval_start if start is None else start

        def body(cell, _):
            nxt = self.table[cell, actions[cell]]
            return nxt, nxt

        _, cells = jax.lax.scan(body, jnp.int32(start), None, length=self.cfg.horizon)
        cells = jnp.concatenate([jnp.asarray([start], jnp.int32), cells])
        at_goal = cells == self.goal
        steps = jnp.where(jnp.any(at_goal), jnp.argmax(at_goal), self.cfg.horizon)
        return cells, steps.astype(jnp.int32)

    def expert_demo(self, pad_to_horizon: bool = True) -> ExpertDemo:
        """The BFS expert's episode; after the goal it keeps choosing 'up' (the goal is absorbing)."""
        path, acts = shortest_path(self.cfg)
        cells, actions = list(path[:-1]), list(acts)
        if pad_to_horizon:
            n_pad = max(self.cfg.horizon - len(actions), 1)
        else:
            n_pad = 1 if self.cfg.absorbing_goal else 0
        cells += [self.goal] * n_pad
        actions += [0] * n_pad
        cells_a, actions_a = np.asarray(cells), np.asarray(actions)
        next_a = self.table_np[cells_a, actions_a]
        obs = np.asarray(self.observe(jnp.asarray(cells_a)))
        return ExpertDemo(cells=cells_a, actions=actions_a, next_cells=next_a,
                          path_cells=np.asarray(path), obs=obs,
                          action_onehot=np.eye(NUM_ACTIONS, dtype=np.float32)[actions_a],
                          next_obs=np.asarray(self.observe(jnp.asarray(next_a))))
