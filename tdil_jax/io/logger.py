"""Host-side metric sinks: JSONL/CSV/TensorBoard logging and a progress bar (curves: `plots`).

Everything here runs on the host between jitted training chunks, never inside
``jit``. Metric values may be Python numbers, numpy arrays or jax scalars;
they are converted with ``float(np.asarray(v))``.

Example:
  >>> with MetricsLogger("runs/hopper") as log, Progress(1_000_000) as bar:
  ...     log.write(50_000, {"eval/return": 812.0}, seed=0)
  ...     bar.update(50_000, ret=812.0)
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import tqdm

__all__ = ["MetricsLogger", "read_jsonl", "Progress", "format_postfix", "format_value"]

_RESERVED = ("step", "seed")


def _to_float(name: str, value: Any) -> float:
    """Converts a scalar metric (number, numpy or jax scalar) to a float."""
    try:
        arr = np.asarray(value)
        if arr.size != 1:
            raise ValueError(f"shape {arr.shape}")
        return float(arr.reshape(()))
    except (TypeError, ValueError) as err:
        raise TypeError(f"metric {name!r} is not a scalar number ({type(value).__name__}: {err})") from None


def _drop_partial_last_line(path: pathlib.Path) -> None:
    """Truncates a row that a killed run left without its newline."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _drop_rows_after(path: pathlib.Path, step: int, is_csv: bool) -> None:
    """Rewrites `path` (atomically) without the rows whose step is past `step`: the rows a
    killed run wrote after its last checkpoint, which its resume writes again."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    from tdil_jax.io import write_text

    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    head, body = (lines[:1], lines[1:]) if is_csv else ([], lines)

    def step_of(line: str) -> float:
        if is_csv:
            first = next(csv.reader([line]), [""])
            return float(first[0]) if first and first[0] else -math.inf
        return float(json.loads(line).get("step", -math.inf)) if line.strip() else -math.inf

    kept = [ln for ln in body if step_of(ln) <= step]
    if len(kept) < len(body):
        write_text(path, "".join(head + kept))


class _TensorBoard:
    """Synchronous TensorBoard scalar writer (tensorboardX event file format).

    ``tensorboardX.SummaryWriter`` writes from a background thread, so its
    ``flush()`` does not guarantee that the last scalars are on disk; this
    writes each event in the calling thread and flushes it.
    """

    def __init__(self, logdir: pathlib.Path):
        from tensorboardX.event_file_writer import EventsWriter  # deferred: imports protobuf
        from tensorboardX.proto import event_pb2, summary_pb2

        self._event_pb2, self._summary_pb2 = event_pb2, summary_pb2
        logdir.mkdir(parents=True, exist_ok=True)
        self._writer = EventsWriter(str(logdir / "events"), filename_suffix=f".{os.getpid()}")
        self._writer.flush()

    def add_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        values = [self._summary_pb2.Summary.Value(tag=t, simple_value=v) for t, v in scalars.items()]
        event = self._event_pb2.Event(wall_time=time.time(), step=step, summary=self._summary_pb2.Summary(value=values))
        self._writer.write_event(event)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class MetricsLogger:
    """Appends metric rows to ``metrics.jsonl``, ``metrics.csv`` and TensorBoard.

    Every sink is flushed after each :meth:`write`, so a killed run keeps all
    rows written so far. Writing into an existing directory appends (a partial
    last line left by a killed run is dropped first); the CSV then keeps the
    header already in the file. ``keep_until=step`` (a resume from the checkpoint at that
    step) first drops the JSONL and CSV rows past it, so no step appears twice; TensorBoard
    keeps its events.

    The CSV columns are fixed by the first row: ``step``, ``seed`` (if given),
    then its metric keys sorted. Later rows leave missing columns empty, and
    keys that are not columns go to JSONL (and TensorBoard) only.

    Args:
      out_dir: directory for the files; created if needed.
      tensorboard: write TensorBoard scalars under ``out_dir/tb``.
      jsonl: write ``out_dir/metrics.jsonl``.
      csv: write ``out_dir/metrics.csv``.
    """

    def __init__(self, out_dir: str | os.PathLike, *, tensorboard: bool = True, jsonl: bool = True, csv: bool = True,
                 keep_until: int | None = None):
        self.out_dir = pathlib.Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.jsonl_path = self.out_dir / "metrics.jsonl"
        self.csv_path = self.out_dir / "metrics.csv"
        self._jsonl = None
        self._csv_file = None
        self._csv_writer = None
        self._csv_columns: list[str] | None = None
        self._tb = None
        self._closed = False
        if keep_until is not None:
            for path, is_csv in ((self.jsonl_path, False), (self.csv_path, True)):
                _drop_partial_last_line(path)
                _drop_rows_after(path, keep_until, is_csv)
        if jsonl:
            _drop_partial_last_line(self.jsonl_path)
            self._jsonl = open(self.jsonl_path, "a", encoding="utf-8")
        if csv:
            self._open_csv()
        if tensorboard:
            self._tb = _TensorBoard(self.out_dir / "tb")

    def _open_csv(self) -> None:
        _drop_partial_last_line(self.csv_path)
        if self.csv_path.is_file() and self.csv_path.stat().st_size > 0:
            with open(self.csv_path, newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), None)
            if header:
                self._csv_columns = header
        self._csv_file = open(self.csv_path, "a", newline="", encoding="utf-8")
        if self._csv_columns is not None:
            self._csv_writer = self._dict_writer(self._csv_columns)

    def _dict_writer(self, columns: list[str]) -> csv.DictWriter:
        return csv.DictWriter(self._csv_file, fieldnames=columns, restval="", extrasaction="ignore")

    def write(self, step: int, metrics: Mapping[str, Any], seed: int | None = None) -> dict[str, Any]:
        """Appends one row of scalar metrics.

        Args:
          step: x-axis value of the row (e.g. env steps so far).
          metrics: metric name -> scalar (number, numpy or jax scalar);
            ``None`` values are skipped. Names ``step``/``seed`` are reserved.
          seed: optional seed of the run; stored as a column and used as the
            TensorBoard tag prefix ``seed{seed}/``.

        Returns:
          The row as written to JSONL.

        Raises:
          TypeError: if a value is not a scalar number.
          ValueError: if a metric is named ``step`` or ``seed``, or the logger is closed.
        """
        if self._closed:
            raise ValueError("MetricsLogger.write() after close()")
        row: dict[str, Any] = {"step": int(np.asarray(step))}
        if seed is not None:
            row["seed"] = int(np.asarray(seed))
        values = {}
        for name, value in metrics.items():
            if name in _RESERVED:
                raise ValueError(f"metric name {name!r} is reserved; rename it")
            if value is not None:
                values[str(name)] = _to_float(name, value)
        row.update(sorted(values.items()))

        if self._jsonl is not None:
            self._jsonl.write(json.dumps(row) + "\n")
            self._jsonl.flush()
        if self._csv_file is not None:
            if self._csv_writer is None:
                self._csv_columns = list(row)
                self._csv_writer = self._dict_writer(self._csv_columns)
                self._csv_writer.writeheader()
            self._csv_writer.writerow(row)
            self._csv_file.flush()
        if self._tb is not None:
            prefix = "" if seed is None else f"seed{row['seed']}/"
            self._tb.add_scalars(row["step"], {prefix + k: v for k, v in values.items()})
        return row

    def close(self) -> None:
        """Flushes and closes all sinks; further calls do nothing."""
        if self._closed:
            return
        self._closed = True
        for f in (self._jsonl, self._csv_file):
            if f is not None:
                f.close()
        if self._tb is not None:
            self._tb.close()

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """Reads the rows of a JSONL metrics file.

    Blank lines are skipped, and so is an unparsable last line (a run killed
    mid-write); an unparsable line elsewhere raises ``ValueError``.

    Args:
      path: file written by :class:`MetricsLogger`.

    Returns:
      One dict per row, in file order.
    """
    lines = pathlib.Path(path).read_text(encoding="utf-8").splitlines()
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except ValueError as err:
            if i == len(lines) - 1:
                break
            raise ValueError(f"{path}:{i + 1}: not valid JSON ({err})") from None
    return rows


def format_value(value: Any) -> str:
    """A number short for a bar or a label: ``3012.4``, ``0.93``, ``1.5e+07``; sequences joined with ``/``."""
    if isinstance(value, str):
        return value
    arr = np.asarray(value)
    if arr.ndim > 0:
        return "/".join(format_value(v) for v in arr.ravel().tolist())
    if arr.dtype.kind in "iub":
        return str(int(arr))
    v = float(arr)
    a = abs(v)
    if not math.isfinite(v):
        return str(v)
    if a >= 1e6 or (0 < a < 0.01):
        return f"{v:.3g}"
    return f"{v:.1f}" if a >= 100 else f"{v:.2f}"


def format_postfix(metrics: Mapping[str, Any]) -> str:
    """Formats metrics short for a progress bar, e.g. ``ret=3012.4 acc=0.99/0.98``.

    Args:
      metrics: name -> number, or a sequence of numbers (joined with ``/``);
        ``None`` values are skipped. Order is kept.

    Returns:
      The space-separated ``name=value`` string.
    """
    return " ".join(f"{k}={format_value(v)}" for k, v in metrics.items() if v is not None)


class Progress:
    """Progress bar over env steps with rate, ETA and the latest metrics.

    Args:
      total_env_steps: env steps of the whole run.
      desc: optional label shown before the bar.
      disable: ``None`` lets tqdm disable the bar when stderr is not a TTY.
      quiet: disable the bar regardless of ``disable``.
    """

    def __init__(self, total_env_steps: int, *, desc: str | None = None, disable: bool | None = None, quiet: bool = False):
        self._bar = tqdm.tqdm(
            total=int(total_env_steps),
            desc=desc,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            disable=True if quiet else disable,
        )
        self.postfix = ""

    @property
    def n(self) -> int:
        """Env steps done so far (the last position given to :meth:`update`)."""
        return int(self._bar.n)

    @property
    def disabled(self) -> bool:
        """Whether the bar is hidden."""
        return bool(self._bar.disable)

    def update(self, env_steps_done_total: int, **postfix: Any) -> None:
        """Moves the bar to an absolute position and shows the given metrics.

        Args:
          env_steps_done_total: env steps done since the start of the run.
          **postfix: metrics to show, formatted by :func:`format_postfix`
            (use ``**{"eval/return": x}`` for names that are not identifiers).
        """
        n = int(np.asarray(env_steps_done_total))
        if postfix:
            self.postfix = format_postfix(postfix)
            self._bar.set_postfix_str(self.postfix, refresh=False)
        delta = n - self._bar.n
        if self._bar.disable:
            self._bar.n = n
        elif delta >= 0:
            self._bar.update(delta)  # keeps tqdm's rate/ETA estimate right
        else:
            self._bar.n = n
            self._bar.refresh()

    @staticmethod
    def write(message: str) -> None:
        """Prints a line without breaking the bar."""
        tqdm.tqdm.write(message)

    def close(self) -> None:
        """Closes the bar."""
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
