"""Tests for tdil_jax.io.logger: metric files, TensorBoard, progress bar."""

import csv
import struct

import numpy as np
import pytest

from tdil_jax.io import logger as lg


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


def test_resume_drops_the_rows_past_its_checkpoint(tmp_path):
    """A run killed after its checkpoint at step 2 wrote rows 3 and 4; its resume writes
    them again, and each step appears once."""
    with lg.MetricsLogger(tmp_path, tensorboard=False) as log:
        for step in (1, 2, 3, 4):
            log.write(step, {"a": float(step)}, seed=0)
    with lg.MetricsLogger(tmp_path, tensorboard=False, keep_until=2) as log:
        for step in (3, 4):
            log.write(step, {"a": 10.0 * step}, seed=0)
    rows = lg.read_jsonl(tmp_path / "metrics.jsonl")
    assert [(r["step"], r["a"]) for r in rows] == [(1, 1.0), (2, 2.0), (3, 30.0), (4, 40.0)]
    assert [(r["step"], r["a"]) for r in _read_csv(tmp_path / "metrics.csv")] == [
        ("1", "1.0"), ("2", "2.0"), ("3", "30.0"), ("4", "40.0")]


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
