"""Figures of the grid world (paper Fig. 1, Fig. 2 and the appendix "expert proximity" figure).

Every function draws on a `matplotlib.figure.Figure` with a `FigureCanvasAgg` (no pyplot
global state) and writes one PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from tdil_jax.gridworld.layout import MOVES, GridConfig, reachability

LABELS = {"bc": "BC", "irl": "basic IRL (GAIL)", "l2": "L2", "tdil": "TDIL",
          "tdil_bc": "TDIL + BC", "l2_bc": "L2 + BC", "tdil_ms": "multi-step TDIL",
          "tdil_ms_bc": "multi-step TDIL + BC"}
COLOURS = {"bc": "tab:purple", "irl": "tab:orange", "l2": "tab:blue", "tdil": "tab:green",
           "tdil_bc": "tab:olive", "l2_bc": "tab:cyan", "tdil_ms": "tab:red", "tdil_ms_bc": "tab:brown"}
STYLES = {"bc": (0, (1, 1)), "l2": (0, (5, 2)), "l2_bc": (0, (2, 2)), "tdil_bc": (0, (6, 1, 1, 1)),
          "tdil_ms_bc": (0, (6, 1, 1, 1))}


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def _grid(ax, cfg: GridConfig, title: str | None = None):
    """Cell lines, walls (red) and the goal (yellow star) on an axis in cell coordinates."""
    ax.set_xlim(-0.5, cfg.width - 0.5)
    ax.set_ylim(-0.5, cfg.height - 0.5)
    ax.set_aspect("equal")
    ax.set_xticks(range(cfg.width))
    ax.set_yticks(range(cfg.height))
    ax.tick_params(labelsize=6, length=0)
    for v in np.arange(-0.5, cfg.width, 1.0):
        ax.axvline(v, color="0.85", lw=0.5, zorder=1)
    for v in np.arange(-0.5, cfg.height, 1.0):
        ax.axhline(v, color="0.85", lw=0.5, zorder=1)
    for (x1, y1), (x2, y2) in cfg.walls:
        if x1 != x2:   # a vertical segment between horizontally adjacent cells
            xm = (x1 + x2) / 2
            ax.plot([xm, xm], [y1 - 0.5, y1 + 0.5], color="red", lw=3, zorder=5, solid_capstyle="butt")
        else:
            ym = (y1 + y2) / 2
            ax.plot([x1 - 0.5, x1 + 0.5], [ym, ym], color="red", lw=3, zorder=5, solid_capstyle="butt")
    ax.plot(*cfg.goal, marker="*", ms=14, color="gold", mec="k", zorder=7)
    if title:
        ax.set_title(title, fontsize=9)


def _path_arrows(ax, cfg: GridConfig, cells, colour="tab:blue", lw=2.0):
    for a, b in zip(cells[:-1], cells[1:]):
        (x1, y1), (x2, y2) = cfg.cell(a), cfg.cell(b)
        if (x1, y1) != (x2, y2):
            ax.annotate("", xy=(x2, y2), xytext=(x1, y1), zorder=6,
                        arrowprops=dict(arrowstyle="->", color=colour, lw=lw))


def plot_environment(cfg: GridConfig, demo, path) -> Path:
    """Fig. 1 (a): the expert path (blue), barriers (red), and the one-step moves onto the
    path from off-path cells (green: the state-action pairs that R_TDIL rewards)."""
    fig = Figure(figsize=(4.6, 4.6))
    ax = fig.add_subplot()
    _grid(ax, cfg, "grid world: expert demo (blue), barriers (red), moves into expert states (green)")
    ax.title.set_fontsize(7)
    path_cells = list(demo.path_cells)
    expert = set(path_cells)
    for i in range(cfg.num_cells):
        if i in expert:
            continue
        x, y = cfg.cell(i)
        for dx, dy in MOVES:
            j = (x + dx, y + dy)
            if 0 <= j[0] < cfg.width and 0 <= j[1] < cfg.height and cfg.index(j) in expert:
                if reachability(cfg)[i, cfg.index(j)]:
                    ax.annotate("", xy=(x + 0.55 * dx, y + 0.55 * dy), xytext=(x, y), zorder=4,
                                arrowprops=dict(arrowstyle="->", color="tab:green", lw=1.2))
    _path_arrows(ax, cfg, path_cells)
    ax.plot(*cfg.expert_start, marker="^", ms=10, color="tab:blue", mec="k", zorder=7)
    ax.plot(*cfg.eval_start, marker="o", ms=9, mfc="none", mec="k", mew=1.5, zorder=7)
    ax.text(cfg.eval_start[0], cfg.eval_start[1] - 0.38, "agent start", ha="center", fontsize=6)
    return _save(fig, path)


def _heat(ax, fig, cfg: GridConfig, values, title, norm=None, cmap="viridis", fmt="{:.2f}"):
    img = np.asarray(values, float).reshape(cfg.height, cfg.width)
    im = ax.imshow(img, origin="lower", cmap=cmap, norm=norm, zorder=0,
                   extent=(-0.5, cfg.width - 0.5, -0.5, cfg.height - 0.5))
    for i, v in enumerate(np.asarray(values, float)):
        x, y = cfg.cell(i)
        ax.text(x, y, fmt.format(v), ha="center", va="center", fontsize=4.5, color="w", zorder=3)
    _grid(ax, cfg, title)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03).ax.tick_params(labelsize=6)


def plot_reward_maps(cfg: GridConfig, maps: dict, demo, path) -> Path:
    """Fig. 1 (b)-(d): the learned/defined reward of every cell.

    `maps`: "irl" [C, 4] R_IRL(s, a) (drawn: max over a), "l2" [C] and "tdil" [C] (the
    reward for arriving in the cell)."""
    fig = Figure(figsize=(13.5, 4.4))
    axes = fig.subplots(1, 3)
    irl = np.asarray(maps["irl"]).max(axis=1)
    _heat(axes[0], fig, cfg, irl, "(b) basic IRL: max_a D_gail(s, a)")
    _heat(axes[1], fig, cfg, maps["l2"], "(c) L2: -min_j ||s' - s^e_j||")
    tdil = np.asarray(maps["tdil"])
    _heat(axes[2], fig, cfg, tdil, "(d) TDIL: sum_j D_hat(s', s^e_j)  (colour: power 0.3)",
          norm=colors.PowerNorm(0.3, vmin=0.0, vmax=max(float(tdil.max()), 1e-6)), fmt="{:.1f}")
    for ax in axes:
        _path_arrows(ax, cfg, list(demo.path_cells), colour="w", lw=1.0)
    return _save(fig, path)


def plot_policies(cfg: GridConfig, policies: dict, trajectories: dict, steps: dict, path) -> Path:
    """Fig. 1 (e)-(h): the mean move direction sum_a pi(a|s) dir(a) of each learned policy,
    with the greedy trajectory from the agent start shaded grey."""
    names = list(policies)
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig = Figure(figsize=(4.3 * cols, 4.4 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols)).reshape(-1)
    xy = np.array([cfg.cell(i) for i in range(cfg.num_cells)], float)
    for ax, name in zip(axes, names):
        probs = np.asarray(policies[name])                               # [C, 4]
        d = probs @ MOVES.astype(float)                                  # [C, 2]
        for c in set(int(i) for i in trajectories[name]):
            x, y = cfg.cell(c)
            ax.add_patch(_rect(x, y))
        ax.quiver(xy[:, 0], xy[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=2.2,
                  width=0.006, color="k", zorder=4)
        s = steps[name]
        _grid(ax, cfg, f"{LABELS.get(name, name)}: "
              + (f"goal in {s} steps" if s < cfg.horizon else f"no goal in {s} steps"))
    for ax in axes[len(names):]:
        ax.set_visible(False)
    return _save(fig, path)


def _rect(x, y):
    from matplotlib.patches import Rectangle
    return Rectangle((x - 0.5, y - 0.5), 1, 1, color="0.75", zorder=0)


def plot_steps_curves(curves: dict, env_steps, horizon: int, shortest: int, path) -> Path:
    """Fig. 2: steps from the agent start to the goal of the greedy policy during training.

    `curves`: name -> [seeds, T]; drawn: the mean over seeds and the min-max band."""
    fig = Figure(figsize=(6.4, 3.8))
    ax = fig.add_subplot()
    for name, c in curves.items():
        c = np.asarray(c, float)
        colour = COLOURS.get(name)
        ax.plot(env_steps, c.mean(axis=0), label=LABELS.get(name, name), color=colour, lw=1.6,
                ls=STYLES.get(name, "-"))
        if c.shape[0] > 1:
            ax.fill_between(env_steps, c.min(axis=0), c.max(axis=0), color=colour, alpha=0.15, lw=0)
    ax.axhline(shortest, color="0.4", ls=":", lw=1)
    ax.text(env_steps[-1], shortest + 0.6, f"shortest path ({shortest})", ha="right", fontsize=7,
            color="0.3")
    ax.set_ylim(0, horizon + 2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"steps per episode (limit {horizon})")
    ax.set_title("greedy steps from the bottom-left start to the goal (mean, min-max over seeds)",
                 fontsize=8)
    ax.legend(fontsize=7, loc="lower left")
    return _save(fig, path)


def plot_proximity(cfg: GridConfig, demo, td_probs, path, accuracy: dict | None = None) -> Path:
    """The appendix figure "expert proximity": which cells reach an expert state in one move,
    exactly and according to the learned D (max_j D(s, s^e_j)), and R_TDIL with the exact
    D* (a sum over the demo's next states, the goal counted once per step spent there)."""
    reach = reachability(cfg)
    expert = np.unique(np.concatenate([demo.cells, demo.next_cells]))
    exact = reach[:, expert].any(axis=1).astype(float)
    learned = np.asarray(td_probs)[:, expert].max(axis=1)
    r_exact = reach[:, np.asarray(demo.next_cells)].sum(axis=1).astype(float)
    fig = Figure(figsize=(13.5, 4.4))
    axes = fig.subplots(1, 3)
    _heat(axes[0], fig, cfg, exact, "expert proximity (exact): some move reaches s^e",
          cmap="YlOrBr", fmt="{:.0f}")
    title = "learned: max_j D(s, s^e_j)"
    if accuracy:
        title += f"  (D acc. all pairs {accuracy['all_pairs']:.3f})"
    _heat(axes[1], fig, cfg, learned, title, cmap="YlOrBr",
          norm=colors.Normalize(0.0, 1.0))
    _heat(axes[2], fig, cfg, r_exact, "R_TDIL with the exact D* (colour: power 0.3)",
          norm=colors.PowerNorm(0.3, vmin=0.0, vmax=max(r_exact.max(), 1.0)), fmt="{:.0f}")
    for ax in axes:
        _path_arrows(ax, cfg, list(demo.path_cells), colour="tab:blue", lw=1.0)
    return _save(fig, path)


def plot_multistep_maps(cfg: GridConfig, learned: dict, exact: dict, demo, path) -> Path:
    """Multi-step reward maps (appendix A5): per cell, R^(k)(s') = sum_j D_hat^(k)(s', s^e_j)
    of the learned heads (top row) and of the exact <= k-step reachability (bottom row),
    one column per key of `learned` / `exact` (e.g. "k=1", "k=2", "k=4", "R_tot")."""
    cols = list(learned)
    fig = Figure(figsize=(4.5 * len(cols), 8.8))
    axes = fig.subplots(2, len(cols), squeeze=False)
    for row, (maps, what) in enumerate(((learned, "learned D_hat"), (exact, "exact"))):
        for ax, name in zip(axes[row], cols):
            v = np.asarray(maps[name], float)
            _heat(ax, fig, cfg, v, f"{name}: {what}  (colour: power 0.3)",
                  norm=colors.PowerNorm(0.3, vmin=0.0, vmax=max(float(v.max()), 1e-6)), fmt="{:.1f}")
            _path_arrows(ax, cfg, list(demo.path_cells), colour="w", lw=1.0)
    return _save(fig, path)


def plot_success_curves(curves: dict, env_steps, path, title: str) -> Path:
    """Fraction of start cells from which the greedy policy reaches the goal, during training.

    `curves`: name -> [seeds, T] fractions; drawn: the mean and the mean +- std band."""
    fig = Figure(figsize=(6.4, 3.8))
    ax = fig.add_subplot()
    for name, c in curves.items():
        c = np.asarray(c, float)
        colour = COLOURS.get(name)
        m, sd = c.mean(axis=0), c.std(axis=0)
        ax.plot(env_steps, m, label=f"{LABELS.get(name, name)} ({c.shape[0]} seeds)", color=colour, lw=1.6,
                ls=STYLES.get(name, "-"))
        ax.fill_between(env_steps, np.clip(m - sd, 0, 1), np.clip(m + sd, 0, 1), color=colour, alpha=0.15, lw=0)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("greedy success from the start cells")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)
