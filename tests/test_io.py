"""The shared IO (tdil_jax.io) and the one eval row (tdil_jax.run.metrics)."""

import dataclasses
import json
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax import io
from tdil_jax.run.metrics import BLIND_KEY, eval_row


def test_json_encoder_knows_numpy_jax_paths_dataclasses_sets():
    @dataclasses.dataclass
    class C:
        a: int = 1

    obj = {"b": np.float32(0.5), "a": np.arange(3), "j": jnp.ones(2), "p": Path("x/y"), "s": {3, 1}, "c": C()}
    text = io.to_json(obj)
    assert text.endswith("\n") and list(json.loads(text)) == sorted(obj)
    assert json.loads(text) == {"a": [0, 1, 2], "b": 0.5, "c": {"a": 1}, "j": [1.0, 1.0], "p": "x/y", "s": [1, 3]}
    assert list(json.loads(io.to_json(obj, sort_keys=False))) == list(obj)
    with pytest.raises(TypeError, match="no JSON encoding for a value of type object"):
        io.to_json({"x": object()})


def test_atomic_writes_leave_the_old_file_and_no_temp_on_error(tmp_path):
    p = io.write_json(tmp_path / "sub" / "a.json", {"k": 1})
    assert json.loads(p.read_text()) == {"k": 1} and oct(p.stat().st_mode & 0o777) == "0o644"
    with pytest.raises(TypeError):
        io.write_json(p, {"k": object()})  # fails before the file is touched
    with pytest.raises(RuntimeError):
        with io.atomic_open(p, "w") as f:
            f.write("half")
            raise RuntimeError("killed mid-write")
    assert json.loads(p.read_text()) == {"k": 1}
    assert [q.name for q in p.parent.iterdir()] == ["a.json"]


def test_eval_row():
    ev = {"return": np.array([1.0, 3.0]), "length": np.array([10, 20])}
    assert eval_row(ev) == {"eval/return": 2.0, "eval/return_std": 1.0, "eval/length": 15.0}
    row = eval_row({**ev, "score": np.array([2.0, 4.0]), "expert_score": np.float32(6.0)}, demo_return=4.0)
    assert row["eval/tdil_return"] == 3.0 and row["eval/expert_score"] == 6.0
    assert row[BLIND_KEY] == 0.5 and row["eval/normalized_return"] == 0.5
    assert math.isnan(eval_row({**ev, "score": np.ones(2), "expert_score": 0.0})[BLIND_KEY])
