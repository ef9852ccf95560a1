"""Tests for tdil_jax.io.plots: learning curves and bands over seeds (moved from test_logger.py
when the plots left logger.py)."""

import math

import numpy as np
import pytest

from tdil_jax.io import plots as pl


def test_plot_curves_png(tmp_path):
    from matplotlib.image import imread

    rows = [{"env_steps": s, "eval/return": math.sqrt(s), "loss": 1.0 / (1 + s)} for s in range(0, 1000, 100)]
    out = pl.plot_curves(rows, tmp_path / "plots" / "curve.png", ys=("eval/return", "loss", "absent"),
                         title="toy", reference={"eval/return": 20.0})
    assert out == tmp_path / "plots" / "curve.png" and out.stat().st_size > 0
    img = imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and np.ptp(img[..., :3]) > 0.1
    assert sorted(p.name for p in out.parent.iterdir()) == ["curve.png"]  # no temp left


def test_plot_curves_seeds_and_mean(tmp_path):
    from matplotlib.image import imread

    rows = [
        {"step": s, "seed": seed, "env_steps": s + 7 * seed, "eval/return": s * (1 + seed) + 0.0}
        for seed in range(3)
        for s in range(0, 500, 50)
    ]
    out = pl.plot_curves(rows, tmp_path / "c.png", reference=300.0)
    assert np.ptp(imread(out)[..., :3]) > 0.1
    grid, mu, _ = pl._mean_curve([pl._curve([r for r in rows if r["seed"] == k], "env_steps", "eval/return")
                                  for k in range(3)])
    assert grid[0] == 14 and grid[-1] == 450 and np.all(np.isfinite(mu))


def test_plot_curves_no_data(tmp_path):
    with pytest.raises(ValueError, match="no rows with 'env_steps'"):
        pl.plot_curves([{"step": 1}], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def _sweep_rows():
    """Rows shaped like a sweep's metrics.jsonl: 2 values x 2 seeds (run ids 0-3), plus a
    training row without the metric and a value with a single seed."""
    rows = []
    for run, (beta, scale) in enumerate([(0.0, 1.0), (0.0, 3.0), (0.5, 10.0), (0.5, 20.0)]):
        for s in (100, 200, 300):
            rows.append({"step": s, "seed": run, "env_steps": s, "sweep/beta": beta,
                         "eval/normalized_return": scale * s / 100})
        rows.append({"step": 350, "seed": run, "env_steps": 350, "sweep/beta": beta, "loss": 1.0})
    rows += [{"step": s, "seed": 9, "env_steps": s, "sweep/beta": 0.9, "eval/normalized_return": 0.5}
             for s in (100, 300)]
    return rows


def test_band_curves_mean_and_std_per_value():
    bands = pl.band_curves(_sweep_rows(), by="sweep/beta")
    assert list(bands) == [0.0, 0.5, 0.9]
    xs, mu, sd, n = bands[0.0]
    np.testing.assert_array_equal(xs, [100, 200, 300])
    np.testing.assert_allclose(mu, [2.0, 4.0, 6.0])          # mean of 1x and 3x
    np.testing.assert_allclose(sd, [1.0, 2.0, 3.0])          # population std over the 2 seeds
    assert n == 2
    xs, mu, sd, n = bands[0.5]
    np.testing.assert_allclose(mu, [15.0, 30.0, 45.0])
    np.testing.assert_allclose(sd, [5.0, 10.0, 15.0])
    xs, mu, sd, n = bands[0.9]                               # one seed: std 0
    np.testing.assert_array_equal(xs, [100, 300])
    np.testing.assert_allclose(mu, [0.5, 0.5])
    assert n == 1 and not sd.any()
    # no grouping column: every run is a seed of one group
    (only,) = pl.band_curves(_sweep_rows()).values()
    assert only[3] == 5 and only[0].tolist() == [100, 200, 300]


def test_band_curves_common_range_of_seeds():
    rows = [{"seed": 0, "env_steps": s, "y": float(s)} for s in (0, 10, 20, 30)]
    rows += [{"seed": 1, "env_steps": s, "y": 0.0} for s in (5, 25)]
    xs, mu, sd, n = pl.band_curves(rows, y="y")[None]
    np.testing.assert_array_equal(xs, [5, 10, 20, 25])       # union of x inside the common range
    np.testing.assert_allclose(mu, [2.5, 5.0, 10.0, 12.5])


def test_plot_bands_png(tmp_path):
    from matplotlib.image import imread

    out = pl.plot_bands(_sweep_rows(), tmp_path / "p" / "bands.png", by="sweep/beta", title="sweep",
                        reference=1.0)
    assert out == tmp_path / "p" / "bands.png"
    img = imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and np.ptp(img[..., :3]) > 0.1
    assert sorted(p.name for p in out.parent.iterdir()) == ["bands.png"]  # no temp left
    with pytest.raises(ValueError, match="no rows with 'env_steps' and 'absent'"):
        pl.plot_bands(_sweep_rows(), tmp_path / "x.png", by="sweep/beta", y="absent")
    assert not (tmp_path / "x.png").exists()


def test_plot_bands_one_panel_per_metric(tmp_path):
    """Several metrics (the nominal return and a protocol's): one panel each, side by side; a
    metric no row holds gets no panel; none at all is refused."""
    from matplotlib.image import imread

    rows = [{**r, "eval/random_start_20/normalized_return": r["eval/normalized_return"] / 2}
            for r in _sweep_rows() if "eval/normalized_return" in r]
    one = imread(pl.plot_bands(rows, tmp_path / "one.png", by="sweep/beta"))
    two = imread(pl.plot_bands(rows, tmp_path / "two.png", by="sweep/beta",
                               y=["eval/normalized_return", "eval/random_start_20/normalized_return", "absent"]))
    assert two.shape[1] > 1.2 * one.shape[1] and two.shape[0] == one.shape[0]
    with pytest.raises(ValueError, match="no rows with 'env_steps' and 'absent' or 'gone'"):
        pl.plot_bands(rows, tmp_path / "x.png", y=["absent", "gone"])
