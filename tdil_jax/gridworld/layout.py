"""A grid layout of the paper's motivation (§3 "Analysis on the Sparse Reward Issue", Fig. 1)
and what is known about it exactly, as numpy tables built once from the frozen `GridConfig`.

Cells are (x, y) with x to the right and y upwards; cell index i = y * width + x. Walls
(the paper's red barriers) sit between two 4-adjacent cells. Four moves: 0 up, 1 right,
2 down, 3 left; a move into a wall or off the grid leaves the agent where it is. The goal
is absorbing (every move from it stays there).

`reachability` is the exact one-step reachability matrix, the target of the optimal
transition discriminator D*(s_i, s_j) = max_a 1[P(s_j | s_i, a) > 0] (paper Eq. 6);
`reachability_within(cfg, k)` is the exact <= k-step one, the target of the multi-step
discriminator D^(k) (appendix A5, docs/MULTISTEP.md). `shortest_path` is the BFS expert,
`proximity_sets` the cell sets of the figures and tests. The device-side dynamics are
`env.GridWorld`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

Cell = tuple[int, int]
Wall = tuple[Cell, Cell]

ACTIONS = ("up", "right", "down", "left")
NUM_ACTIONS = 4
MOVES = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]], np.int32)   # (dx, dy) per action

# Default layout (10 x 10, goal near the top-right corner in a pocket open to the south):
# barrier segments run beside the expert path, so the cells on their far side are
# geometrically next to an expert state but not one move from it.
DEFAULT_WALLS: tuple[Wall, ...] = (
    # south of the path's first leg (y = 3, x = 0..5): the cells below are behind a wall
    *(((x, 2), (x, 3)) for x in range(0, 6)),
    # ... and closed to the east, so that pocket opens only along the bottom row
    ((5, 2), (6, 2)), ((5, 1), (6, 1)),
    # west of the northward leg (x = 8, y = 4..6); (8, 7), the cell below the goal, stays
    # open so that no one can idle there by bumping
    *(((7, y), (8, y)) for y in range(4, 7)),
    # the goal's pocket: walls west, east and north of the goal (8, 8)
    ((7, 8), (8, 8)), ((8, 8), (9, 8)), ((8, 8), (8, 9)),
)


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """A grid layout. Change it with `dataclasses.replace`.

    Attributes:
        width: number of columns (x).
        height: number of rows (y).
        goal: the absorbing goal cell (x, y).
        expert_start: where the expert's demonstration starts.
        eval_start: the start of the greedy evaluation rollout (paper: bottom-left).
        walls: barrier segments, each a pair of 4-adjacent cells it separates.
        horizon: episode length (paper Fig. 2: a limit of 50 steps).
        absorbing_goal: every move from the goal stays at the goal.
        start_cells: where episodes start, uniformly; empty: every cell (the paper's p0).

    Observations are one-hot cells: [width * height] float32.
    """

    width: int = 10
    height: int = 10
    goal: Cell = (8, 8)
    expert_start: Cell = (0, 3)
    eval_start: Cell = (0, 0)
    walls: tuple[Wall, ...] = DEFAULT_WALLS
    horizon: int = 50
    absorbing_goal: bool = True
    start_cells: tuple[Cell, ...] = ()

    def __post_init__(self):
        if self.width < 1 or self.height < 1 or self.width * self.height < 2:
            raise ValueError(f"grid must have at least 2 cells, got {self.width}x{self.height}")
        for name in ("goal", "expert_start", "eval_start"):
            self._check_cell(getattr(self, name), name)
        for c in self.start_cells:
            self._check_cell(c, "start cell")
        for a, b in self.walls:
            self._check_cell(a, "wall cell")
            self._check_cell(b, "wall cell")
            if abs(a[0] - b[0]) + abs(a[1] - b[1]) != 1:
                raise ValueError(f"wall {a}|{b} must separate two 4-adjacent cells")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")

    def _check_cell(self, c, name):
        if len(c) != 2 or not (0 <= c[0] < self.width and 0 <= c[1] < self.height):
            raise ValueError(f"{name} {c} is outside the {self.width}x{self.height} grid")

    @property
    def num_cells(self) -> int:
        return self.width * self.height

    @property
    def obs_size(self) -> int:
        return self.num_cells

    def index(self, cell: Cell) -> int:
        return int(cell[1]) * self.width + int(cell[0])

    def cell(self, index: int) -> Cell:
        return int(index) % self.width, int(index) // self.width


# Static tables (numpy, from the layout) -------------------------------------------------
def blocked_moves(cfg: GridConfig) -> np.ndarray:
    """[num_cells, 4] bool: the move leaves the cell in place (a wall or the grid's edge)."""
    blocked = np.zeros((cfg.num_cells, NUM_ACTIONS), bool)
    walls = {frozenset((tuple(a), tuple(b))) for a, b in cfg.walls}
    for i in range(cfg.num_cells):
        x, y = cfg.cell(i)
        for a, (dx, dy) in enumerate(MOVES):
            nx, ny = x + dx, y + dy
            off = not (0 <= nx < cfg.width and 0 <= ny < cfg.height)
            blocked[i, a] = off or frozenset(((x, y), (nx, ny))) in walls
    return blocked


def transition_table(cfg: GridConfig) -> np.ndarray:
    """[num_cells, 4] int32: the cell each move leads to (deterministic dynamics)."""
    blocked = blocked_moves(cfg)
    idx = np.arange(cfg.num_cells)
    delta = MOVES[:, 0][None, :] + cfg.width * MOVES[:, 1][None, :]        # [1, 4]
    nxt = np.where(blocked, idx[:, None], idx[:, None] + delta).astype(np.int32)
    if cfg.absorbing_goal:
        nxt[cfg.index(cfg.goal)] = cfg.index(cfg.goal)
    return nxt


def reachability(cfg: GridConfig) -> np.ndarray:
    """Exact one-step reachability: R[i, j] = some move takes cell i to cell j (paper Eq. 6).

    Bumping into a wall or the edge keeps the agent in place, so R[i, i] holds for such
    cells (and for the absorbing goal)."""
    nxt = transition_table(cfg)
    reach = np.zeros((cfg.num_cells, cfg.num_cells), bool)
    reach[np.repeat(np.arange(cfg.num_cells), NUM_ACTIONS), nxt.reshape(-1)] = True
    return reach


def reachability_within(cfg: GridConfig, k: int) -> np.ndarray:
    """Exact <= k-step reachability: R[i, j] = some sequence of 1..k moves takes i to j.

    The target of D^(k), whose positives are (s_t, s_{t+i}) with 1 <= i <= k. Monotone in
    k; the diagonal holds wherever a cycle of length <= k returns (a bump, or two moves
    out and back for k >= 2)."""
    return within_k_steps(reachability(cfg), k)


def within_k_steps(step_reach: np.ndarray, k: int) -> np.ndarray:
    """<= k-step reachability of any finite system from its one-step matrix [S, S] bool."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    step = np.asarray(step_reach).astype(np.int64)
    reach, frontier = step > 0, step > 0
    for _ in range(k - 1):
        frontier = (frontier.astype(np.int64) @ step) > 0   # exactly one more move
        reach |= frontier
    return reach


def cell_xy(cfg: GridConfig) -> np.ndarray:
    """[num_cells, 2] float32 (x, y) coordinates of every cell."""
    i = np.arange(cfg.num_cells)
    return np.stack([i % cfg.width, i // cfg.width], -1).astype(np.float32)


def shortest_path(cfg: GridConfig, start: Cell | None = None,
                  order: tuple[int, ...] = (1, 0, 3, 2)) -> tuple[list[int], list[int]]:
    """A shortest path (walls respected) from `start` (default `expert_start`) to the goal.

    Descends the BFS distance to the goal; where several moves do, the first in `order`
    (default right, up, left, down) wins. Returns (cells, actions): cells[0] = start,
    cells[-1] = goal, len(actions) = len(cells) - 1."""
    nxt, dist = transition_table(cfg), distances_to_goal(cfg)
    i = cfg.index(cfg.expert_start if start is None else start)
    if dist[i] < 0:
        raise ValueError(f"the goal {cfg.goal} is unreachable from {cfg.cell(i)}")
    cells, actions = [i], []
    while dist[i] > 0:
        a = next(a for a in order if dist[nxt[i, a]] == dist[i] - 1)
        i = int(nxt[i, a])
        cells.append(i)
        actions.append(a)
    return cells, actions


def distances_to_goal(cfg: GridConfig) -> np.ndarray:
    """[num_cells] int: the fewest moves from each cell to the goal (walls respected; -1: never)."""
    return distances_to(cfg, [cfg.index(cfg.goal)])


def distances_to(cfg: GridConfig, targets) -> np.ndarray:
    """[num_cells] int: the fewest moves from each cell to the nearest of the cell indices
    `targets` (0 on them; walls respected; -1: never)."""
    nxt = transition_table(cfg)
    targets = np.asarray(targets, np.int64)
    big = cfg.num_cells + 1
    dist = np.full(cfg.num_cells, big, np.int64)
    dist[targets] = 0
    for _ in range(cfg.num_cells):                      # Bellman relaxation to the fixed point
        dist = np.minimum(dist, 1 + dist[nxt].min(axis=1))
        dist[targets] = 0
    return np.where(dist >= big, -1, dist)


# Cell sets used by the figures and the tests -------------------------------------------
def neighbours(cfg: GridConfig, i: int) -> list[int]:
    """4-adjacent cells of i inside the grid, walls ignored (geometric neighbours)."""
    x, y = cfg.cell(i)
    out = []
    for dx, dy in MOVES:
        nx, ny = x + dx, y + dy
        if 0 <= nx < cfg.width and 0 <= ny < cfg.height:
            out.append(cfg.index((nx, ny)))
    return out


def proximity_sets(cfg: GridConfig, expert_cells) -> dict[str, np.ndarray]:
    """Cells off the expert path split by how they relate to it (appendix "expert proximity").

    Returns a dict of int arrays:
        expert: the expert states.
        proximity: not expert, and some single move reaches an expert state.
        behind_wall: not expert, 4-adjacent to an expert state, but no move reaches one.
    """
    reach = reachability(cfg)
    expert = np.unique(np.asarray(expert_cells))
    is_expert = np.zeros(cfg.num_cells, bool)
    is_expert[expert] = True
    can_reach = reach[:, expert].any(axis=1)
    beside = np.array([any(is_expert[j] for j in neighbours(cfg, i)) for i in range(cfg.num_cells)])
    return {"expert": expert,
            "proximity": np.flatnonzero(~is_expert & can_reach),
            "behind_wall": np.flatnonzero(~is_expert & beside & ~can_reach)}
