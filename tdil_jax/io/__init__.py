"""File writing shared by checkpoints, demos, logs, plots and videos: atomic writes and one
JSON encoder. Readers never see a half-written file: everything is written to a temp file
beside its target, flushed to disk and renamed onto it."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from pathlib import Path
import tempfile
from typing import Any

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp"):
    """Yields a temp path beside `path` (its directory is created); on success the file is
    synced to disk and renamed onto `path` (mode 0644), on error removed. `suffix` is the
    temp file's extension, for writers that choose a format by it (imageio)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb"):
    """Yields a file open for writing whose contents land at `path` atomically (`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, mode) as f:
        yield f


def json_default(obj: Any) -> Any:
    """The JSON encoding of values the json module does not know: numpy and jax scalars and
    arrays (as numbers and lists), paths (as strings), dataclasses (as dicts), sets (sorted)."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=str)
    if hasattr(obj, "__array__"):  # numpy / jax arrays
        return np.asarray(obj).tolist()
    raise TypeError(f"no JSON encoding for a value of type {type(obj).__name__}")


def to_json(obj: Any, *, sort_keys: bool = True) -> str:
    """`obj` as indented JSON text with a final newline (raises TypeError / ValueError)."""
    return json.dumps(obj, indent=2, sort_keys=sort_keys, default=json_default) + "\n"


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Writes `text` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, *, sort_keys: bool = True) -> Path:
    """Writes `obj` as JSON atomically; the text is made before the file is touched."""
    return write_text(path, to_json(obj, sort_keys=sort_keys))
