"""Tests for tdil_jax.logger: metric files, TensorBoard, progress bar, plots."""

import csv
import math
import struct

import numpy as np
import pytest

from tdil_jax import logger as lg


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _tb_scalars(tb_dir):
    """Returns [(tag, step, value)] from the TensorBoard event files in tb_dir."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(tb_dir.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        pos = 0
        while pos + 12 <= len(data):  # TFRecord: u64 length, u32 crc, data, u32 crc
            (n,) = struct.unpack("<Q", data[pos : pos + 8])
            event = event_pb2.Event.FromString(data[pos + 12 : pos + 12 + n])
            pos += 12 + n + 4
            for v in event.summary.value:
                out.append((v.tag, event.step, v.simple_value))
    return out


def test_rows_round_trip_jsonl_and_csv(tmp_path):
    rows = [
        (1000, {"eval/return": 12.5, "loss": np.float32(0.25), "acc": np.array(1.0)}),
        (2000, {"eval/return": 30.0, "loss": 0.125, "acc": 0.5}),
    ]
    with lg.MetricsLogger(tmp_path) as log:
        for step, m in rows:
            log.write(step, m)
    got = lg.read_jsonl(tmp_path / "metrics.jsonl")
    assert got == [{"step": s, **{k: float(v) for k, v in sorted(m.items())}} for s, m in rows]
    assert list(got[0]) == ["step", "acc", "eval/return", "loss"]

    table = _read_csv(tmp_path / "metrics.csv")
    assert list(table[0]) == ["step", "acc", "eval/return", "loss"]
    for (step, m), r in zip(rows, table):
        assert int(r["step"]) == step
        assert {k: float(r[k]) for k in m} == {k: float(v) for k, v in m.items()}


def test_jax_scalars_accepted(tmp_path):
    jnp = pytest.importorskip("jax.numpy")
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        log.write(jnp.int32(7), {"x": jnp.float32(1.5), "y": jnp.ones((1,))})
    assert lg.read_jsonl(tmp_path / "metrics.jsonl") == [{"step": 7, "x": 1.5, "y": 1.0}]


def test_bad_values_rejected(tmp_path):
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        with pytest.raises(TypeError, match="metric 'v'"):
            log.write(0, {"v": np.zeros(3)})
        with pytest.raises(TypeError, match="metric 's'"):
            log.write(0, {"s": "abc"})
        with pytest.raises(ValueError, match="reserved"):
            log.write(0, {"step": 1.0})


def test_flushed_without_close(tmp_path):
    log = lg.MetricsLogger(tmp_path)
    log.write(1, {"a": 1.0})
    log.write(2, {"a": 2.0})
    assert [r["a"] for r in lg.read_jsonl(tmp_path / "metrics.jsonl")] == [1.0, 2.0]
    assert [r["a"] for r in _read_csv(tmp_path / "metrics.csv")] == ["1.0", "2.0"]
    assert [s for _, s, _ in _tb_scalars(tmp_path / "tb")] == [1, 2]
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="after close"):
        log.write(3, {"a": 3.0})


def test_csv_columns_fixed_by_first_row(tmp_path):
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        log.write(1, {"b": 1.0, "a": 2.0}, seed=3)
        log.write(2, {"a": 4.0, "new": 5.0}, seed=3)
    table = _read_csv(tmp_path / "metrics.csv")
    assert list(table[0]) == ["step", "seed", "a", "b"]
    assert table[1] == {"step": "2", "seed": "3", "a": "4.0", "b": ""}
    assert lg.read_jsonl(tmp_path / "metrics.jsonl")[1] == {"step": 2, "seed": 3, "a": 4.0, "new": 5.0}


def test_append_to_existing_run_keeps_header(tmp_path):
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        log.write(1, {"a": 1.0, "b": 2.0})
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"step": 2, "a"')  # a run killed mid-line
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        log.write(3, {"b": 3.0})
    assert [r["step"] for r in lg.read_jsonl(tmp_path / "metrics.jsonl")] == [1, 3]
    table = _read_csv(tmp_path / "metrics.csv")
    assert list(table[0]) == ["step", "a", "b"] and table[1] == {"step": "3", "a": "", "b": "3.0"}


def test_read_jsonl_tolerates_only_a_broken_last_line(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text('{"step": 1}\n\n{"step": 2}\n{"ste')
    assert lg.read_jsonl(p) == [{"step": 1}, {"step": 2}]
    p.write_text('{"step": 1}\n{"ste\n{"step": 2}\n')
    with pytest.raises(ValueError, match=":2: not valid JSON"):
        lg.read_jsonl(p)


def test_tensorboard_event_file_and_seed_tags(tmp_path):
    with lg.MetricsLogger(tmp_path, jsonl=False, csv=False) as log:
        log.write(10, {"eval/return": 1.5})
        log.write(20, {"eval/return": 2.5}, seed=4)
    assert not (tmp_path / "metrics.jsonl").exists() and not (tmp_path / "metrics.csv").exists()
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert _tb_scalars(tmp_path / "tb") == [("eval/return", 10, 1.5), ("seed4/eval/return", 20, 2.5)]


def test_format_postfix():
    s = lg.format_postfix({"ret": 3012.44, "rel": 0.9312, "acc": (0.991, 0.98, 0.97), "n": 5, "skip": None})
    assert s == "ret=3012.4 rel=0.93 acc=0.99/0.98/0.97 n=5"
    assert lg.format_postfix({"a": 1.5e7, "b": 0.00123, "c": float("nan")}) == "a=1.5e+07 b=0.00123 c=nan"


def test_progress_disabled_updates_position():
    with lg.Progress(1000, disable=True) as bar:
        assert bar.disabled and bar.n == 0
        bar.update(250, ret=1.0)
        assert bar.n == 250 and bar.postfix == "ret=1.00"
        bar.update(900, **{"eval/return": 3012.4, "acc": [0.99, 0.98]})
        assert bar.n == 900 and bar.postfix == "eval/return=3012.4 acc=0.99/0.98"
    assert lg.Progress(10, quiet=True, disable=False).disabled


def test_progress_enabled_shows_rate_and_postfix(capsys):
    bar = lg.Progress(1000, desc="train", disable=False)  # tqdm writes to the captured stderr
    bar._bar.mininterval = 0
    bar.update(400, ret=12.0)
    bar.update(300)  # going back is allowed
    assert bar.n == 300
    bar.update(1000)
    bar.close()
    text = capsys.readouterr().err
    assert "train" in text and "ret=12.00" in text and "step/s" in text and "1.00k/1.00k" in text


def test_plot_curves_png(tmp_path):
    from matplotlib.image import imread

    rows = [{"env_steps": s, "eval/return": math.sqrt(s), "loss": 1.0 / (1 + s)} for s in range(0, 1000, 100)]
    out = lg.plot_curves(rows, tmp_path / "plots" / "curve.png", ys=("eval/return", "loss", "absent"),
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
    out = lg.plot_curves(rows, tmp_path / "c.png", reference=300.0)
    assert np.ptp(imread(out)[..., :3]) > 0.1
    grid, mu, _ = lg._mean_curve([lg._curve([r for r in rows if r["seed"] == k], "env_steps", "eval/return")
                                  for k in range(3)])
    assert grid[0] == 14 and grid[-1] == 450 and np.all(np.isfinite(mu))


def test_plot_curves_no_data(tmp_path):
    with pytest.raises(ValueError, match="no rows with 'env_steps'"):
        lg.plot_curves([{"step": 1}], tmp_path / "x.png")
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
    bands = lg.band_curves(_sweep_rows(), by="sweep/beta")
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
    (only,) = lg.band_curves(_sweep_rows()).values()
    assert only[3] == 5 and only[0].tolist() == [100, 200, 300]


def test_band_curves_common_range_of_seeds():
    rows = [{"seed": 0, "env_steps": s, "y": float(s)} for s in (0, 10, 20, 30)]
    rows += [{"seed": 1, "env_steps": s, "y": 0.0} for s in (5, 25)]
    xs, mu, sd, n = lg.band_curves(rows, y="y")[None]
    np.testing.assert_array_equal(xs, [5, 10, 20, 25])       # union of x inside the common range
    np.testing.assert_allclose(mu, [2.5, 5.0, 10.0, 12.5])


def test_plot_bands_png(tmp_path):
    from matplotlib.image import imread

    out = lg.plot_bands(_sweep_rows(), tmp_path / "p" / "bands.png", by="sweep/beta", title="sweep",
                        reference=1.0)
    assert out == tmp_path / "p" / "bands.png"
    img = imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and np.ptp(img[..., :3]) > 0.1
    assert sorted(p.name for p in out.parent.iterdir()) == ["bands.png"]  # no temp left
    with pytest.raises(ValueError, match="no rows with 'env_steps' and 'absent'"):
        lg.plot_bands(_sweep_rows(), tmp_path / "x.png", by="sweep/beta", y="absent")
    assert not (tmp_path / "x.png").exists()
