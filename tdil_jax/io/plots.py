"""Learning curves from metric rows (`logger.read_jsonl` / a run's metrics.jsonl) as PNGs:
one panel per metric with per-seed lines and their mean (`plot_curves`), and mean ± std
bands over seeds per value of a sweep column (`band_curves`, `plot_bands`). Figures are
drawn on an Agg canvas, never through pyplot's global state, and written atomically.
"""

from __future__ import annotations

import math
import os
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from tdil_jax.io import atomic_open
from tdil_jax.io.logger import format_value

__all__ = ["plot_curves", "band_curves", "plot_bands"]


def _finite(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _curve(rows: Iterable[Mapping[str, Any]], x: str, y: str) -> tuple[np.ndarray, np.ndarray]:
    """Sorted (x, y) points of rows that have both keys; a repeated x keeps the last."""
    points: dict[float, float] = {}
    for row in rows:
        xv, yv = _finite(row.get(x)), _finite(row.get(y))
        if xv is not None and yv is not None:
            points[xv] = yv
    xs = np.asarray(sorted(points), float)
    return xs, np.asarray([points[v] for v in xs], float)


def _mean_curve(curves: Sequence[tuple[np.ndarray, np.ndarray]]):
    """Mean and std of curves, interpolated on the union of x in their common range."""
    lo = max(c[0][0] for c in curves)
    hi = min(c[0][-1] for c in curves)
    grid = np.unique(np.concatenate([c[0] for c in curves]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    if grid.size == 0:
        return None
    vals = np.stack([np.interp(grid, xs, ys) for xs, ys in curves])
    return grid, vals.mean(0), vals.std(0)


def plot_curves(
    rows: Sequence[Mapping[str, Any]],
    out_png: str | os.PathLike,
    *,
    x: str = "env_steps",
    ys: Sequence[str] = ("eval/return",),
    title: str | None = None,
    reference: float | Mapping[str, float] | None = None,
    group: str | None = None,
) -> pathlib.Path:
    """Plots metric curves to a PNG, written atomically.

    One subplot per key of ``ys`` that some row has. If rows carry a ``seed``
    key, each seed gets a thin line and the mean over seeds (± std, on the
    x range all seeds cover) a thick one. With ``group`` (a key of the rows, e.g. a
    sweep's setting written "bc_weight=100"), the runs of one group share a colour and
    a label, and the band is drawn per group, over that group's runs only (none for a
    group of one run).

    Args:
      rows: metric rows, e.g. from :func:`read_jsonl`.
      out_png: output path; its directory is created if needed.
      x: key of the x axis.
      ys: keys to plot; an entry may be a tuple of keys drawn in one subplot.
      title: optional figure title.
      reference: value drawn as a dashed horizontal line labelled "demo" (e.g.
        the demo return) in every subplot, or a dict y key -> value for
        chosen subplots only.

    Returns:
      The path of the PNG.

    Raises:
      ValueError: if no row has ``x`` together with any key of ``ys``.
    """
    # Figure + Agg canvas directly: never touches pyplot's global backend/state.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = list(rows)
    seeded = any("seed" in r for r in rows)
    groups: dict[Any, list] = {}
    for r in rows:
        groups.setdefault(r.get("seed") if seeded else None, []).append(r)
    label_of = {s: str(g[0].get(group)) for s, g in groups.items()} if group and seeded else None
    panels = [(y,) if isinstance(y, str) else tuple(y) for y in ys]
    has = lambda y: any(_curve(g, x, y)[0].size for g in groups.values())
    present = [tuple(y for y in panel if has(y)) for panel in panels]
    present = [panel for panel in present if panel]
    if not present:
        have = sorted({k for r in rows for k in r})
        raise ValueError(f"no rows with {x!r} and any of {list(ys)}; keys present: {have}")

    fig = Figure(figsize=(7.0, 2.8 * len(present) + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(present), 1, sharex=True, squeeze=False)[:, 0]
    for ax, panel in zip(axes, present):
        for j, y in enumerate(panel):
            curves = [(s, _curve(g, x, y)) for s, g in sorted(groups.items(), key=lambda kv: str(kv[0]))]
            curves = [(s, c) for s, c in curves if c[0].size]
            if label_of is not None:
                _grouped(ax, curves, label_of, j, y if len(panel) > 1 else None, sorted(set(label_of.values())))
            elif seeded:
                if len(panel) == 1:
                    for i, (s, (xs, yv)) in enumerate(curves):
                        ax.plot(xs, yv, color=f"C{i % 10}", lw=1.0, alpha=0.55,
                                marker="." if xs.size < 30 else None, label=f"seed {s}")
                mean = _mean_curve([c for _, c in curves]) if len(curves) > 1 else None
                if mean is not None:
                    gx, mu, sd = mean
                    color = "k" if len(panel) == 1 else f"C{j % 10}"
                    ax.fill_between(gx, mu - sd, mu + sd, color=color, alpha=0.12, lw=0)
                    ax.plot(gx, mu, color=color, lw=2.0,
                            label=f"{'' if len(panel) == 1 else _series_name(y) + ' '}mean ({len(curves)} seeds)")
            else:
                xs, yv = curves[0][1]
                ax.plot(xs, yv, color=f"C{j % 10}", lw=1.5, marker="." if xs.size < 30 else None,
                        label=y if len(panel) == 1 else _series_name(y))
            ref = reference.get(y) if isinstance(reference, Mapping) else reference
            if ref is not None:
                ax.axhline(float(ref), color="tab:red", ls="--", lw=1.2, label="demo")
                ax.update_datalim([(ax.dataLim.x0, float(ref))])  # keep the line inside the y margins
                ax.autoscale_view()
        ax.set_ylabel(panel[0] if len(panel) == 1 else _panel_label(panel))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(x)
    if title:
        fig.suptitle(title)
    return _save_png(fig, out_png)


def _series_name(key: str) -> str:
    """A curve's name in a panel of several: `eval/<protocol>/x` -> the protocol, `eval/x` ->
    "nominal" when a protocol's curve shares the panel, else the key's last part."""
    parts = key.split("/")
    return parts[1] if len(parts) == 3 and parts[0] == "eval" else "nominal" if parts[0] == "eval" else parts[-1]


def _panel_label(panel) -> str:
    last = {p.split("/")[-1] for p in panel}
    if len(last) == 1:   # one metric under several protocols
        return f"{last.pop()}"
    return ", ".join(p.split("/")[-1] for p in panel)


def _grouped(ax, curves, label_of: dict, j: int, key: str | None, every: list) -> None:
    """`plot_curves` with groups: thin lines per run in its group's colour (the same in every
    panel: its place in `every`, all groups' labels), a band per group of several runs; `key`
    names the metric in the labels when a panel holds several."""
    for label in sorted({label_of[s] for s, _ in curves}):
        mine = [c for s, c in curves if label_of[s] == label]
        color = f"C{(every.index(label) + j * len(every)) % 10}"
        name = label if key is None else f"{_series_name(key)}, {label}"
        for i, (xs, yv) in enumerate(mine):
            ax.plot(xs, yv, color=color, lw=1.0 if len(mine) > 1 else 1.6, alpha=0.55 if len(mine) > 1 else 1.0,
                    marker="." if xs.size < 30 else None, label=name if i == 0 and len(mine) == 1 else None)
        mean = _mean_curve(mine) if len(mine) > 1 else None
        if mean is not None:
            gx, mu, sd = mean
            ax.fill_between(gx, mu - sd, mu + sd, color=color, alpha=0.15, lw=0)
            ax.plot(gx, mu, color=color, lw=2.0, label=f"{name}: mean ({len(mine)} seeds)")


def _save_png(fig, out_png: str | os.PathLike) -> pathlib.Path:
    """Writes a figure to a PNG atomically; creates the directory."""
    with atomic_open(out_png) as f:
        fig.savefig(f, format="png", dpi=110)
    return pathlib.Path(out_png)


def _sort_key(value: Any):
    v = _finite(value)
    return (0, v, "") if v is not None else (1, 0.0, str(value))


def band_curves(
    rows: Iterable[Mapping[str, Any]],
    *,
    by: str | None = None,
    x: str = "env_steps",
    y: str = "eval/normalized_return",
) -> dict[Any, tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """Mean and std over seeds of one metric, for each value of a grouping column.

    Rows are grouped by ``row[by]`` (e.g. ``"sweep/beta"`` in the rows of a sweep's
    ``metrics.jsonl``; ``None``: one group), then by ``row["seed"]``. Each seed's curve is
    interpolated on the x values of the range that all seeds of its group cover, as in
    :func:`plot_curves`. A group of one seed has std 0. Rows without ``x`` or ``y`` are
    skipped, and so are groups with no such row or whose seeds share no x range.

    Args:
      rows: metric rows, e.g. from :func:`read_jsonl`.
      by: key of the grouping column, or ``None``.
      x: key of the x axis.
      y: key of the metric.

    Returns:
      ``{group value: (xs, mean, std, number of seeds)}``, in ascending order of value
      (numbers first).
    """
    groups: dict[Any, dict[Any, list]] = {}
    for r in rows:
        groups.setdefault(None if by is None else r.get(by), {}).setdefault(r.get("seed"), []).append(r)
    out = {}
    for value in sorted(groups, key=_sort_key):
        curves = [_curve(g, x, y) for _, g in sorted(groups[value].items(), key=lambda kv: str(kv[0]))]
        curves = [c for c in curves if c[0].size]
        if not curves:
            continue
        mean = _mean_curve(curves)
        if mean is not None:
            out[value] = (*mean, len(curves))
    return out


def plot_bands(
    rows: Sequence[Mapping[str, Any]],
    out_png: str | os.PathLike,
    *,
    by: str | None = None,
    x: str = "env_steps",
    y: str | Sequence[str] = "eval/normalized_return",
    title: str | None = None,
    reference: float | None = None,
) -> pathlib.Path:
    """One mean curve with a ± std band over seeds per value of ``by``; one panel per metric.

    The curves are those of :func:`band_curves`; use it for a sweep's settings, e.g.
    ``plot_bands(read_jsonl(out / "metrics.jsonl"), out / "bands.png", by="sweep/beta")``.

    Args:
      rows: metric rows with a ``seed`` key (rows without one form one seed).
      out_png: output path; its directory is created if needed.
      by: key of the grouping column (the legend shows its last ``/`` part), or ``None``.
      x: key of the x axis.
      y: key of the metric, or several (e.g. the nominal return and each robust protocol's),
        each in a panel of its own with a shared y axis; a metric no row holds gets no panel.
      title: optional figure title.
      reference: value drawn as a dashed horizontal line labelled "demo".

    Returns:
      The path of the PNG, written atomically.

    Raises:
      ValueError: if no row has ``x`` and any ``y``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = list(rows)
    ys = [y] if isinstance(y, str) else list(y)
    panels = [(k, b) for k in ys if (b := band_curves(rows, by=by, x=x, y=k))]
    if not panels:
        have = sorted({k for r in rows for k in r})
        raise ValueError(f"no rows with {x!r} and {' or '.join(map(repr, ys))}; keys present: {have}")
    name = None if by is None else by.split("/")[-1]
    n = len(panels)
    fig = Figure(figsize=(7.0 if n == 1 else 4.6 * n, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
    values = sorted({v for _, b in panels for v in b}, key=_sort_key)   # one colour per value in all panels
    for ax, (key, bands) in zip(axes, panels):
        for value, (xs, mu, sd, k) in bands.items():
            color = f"C{values.index(value) % 10}"
            shown = format_value(value) if _finite(value) is not None else str(value)
            label = f"{name}={shown}" if name is not None else "runs"
            ax.fill_between(xs, mu - sd, mu + sd, color=color, alpha=0.2, lw=0)
            ax.plot(xs, mu, color=color, lw=2.0, marker="." if xs.size < 30 else None,
                    label=f"{label} ({k} seed{'s' if k != 1 else ''})")
        if reference is not None:
            ax.axhline(float(reference), color="tab:red", ls="--", lw=1.2, label="demo")
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
        if n > 1:
            ax.set_title(_series_name(key) if key.startswith("eval/") else key, fontsize="medium")
    axes[0].set_ylabel(f"{ys[0] if n == 1 else ys[0].split('/')[-1]} (mean ± std over seeds)")
    axes[0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return _save_png(fig, out_png)
