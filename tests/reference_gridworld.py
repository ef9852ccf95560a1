"""The grid world's training, saved once as a reference for restructures that must not change
behaviour (issue 18): the SHA-256 of every leaf of the final train state and of every metric
curve of `train_methods`, for the run that tests/test_gridworld.py's `trained` fixture
trains (L2, TDIL and multi-step TDIL, one seed, 1,200 iterations), so the check costs no
compile of its own. Digests rather than arrays: the run's state is ~2 MB.

    PYTHONPATH=$PWD python tests/reference_gridworld.py   # rewrites tests/data/gridworld_ref.json

The configs are pinned by their full field dicts in the JSON. Only public entry points are
called (make_trainer, train_methods).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

REF_JSON = Path(__file__).parent / "data" / "gridworld_ref.json"

# the `trained` fixture of tests/test_gridworld.py, on the default GridConfig()
AGENT = dict(methods=("l2", "tdil", "tdil_ms"), seeds=1, multistep_ks=(1, 2))


def as_dict(cfg) -> dict:
    """A frozen config's fields as JSON values (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def digests(result) -> dict[str, str]:
    """key -> SHA-256 of the bytes, dtype and shape of each final-state leaf (PRNG keys as
    their data) and each metric curve of a `RunResult`."""
    def sha(x):
        x = np.ascontiguousarray(x)
        return hashlib.sha256(f"{x.dtype}{x.shape}".encode() + x.tobytes()).hexdigest()

    out = {}
    for path, x in jax.tree_util.tree_flatten_with_path(result.state)[0]:
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        out[f"state{jax.tree_util.keystr(path)}"] = sha(jax.device_get(x))
    out.update({f"metrics/{k}": sha(v) for k, v in result.metrics.items()})
    return out


def main() -> int:
    from tdil_jax.gridworld import AgentConfig, GridConfig, make_trainer, train_methods

    grid, agent = GridConfig(), AgentConfig(**AGENT)
    d = digests(train_methods(make_trainer(grid, agent)))
    REF_JSON.parent.mkdir(exist_ok=True)
    REF_JSON.write_text(json.dumps({"grid": as_dict(grid), "agent": as_dict(agent), "sha256": d},
                                   indent=1, sort_keys=True) + "\n")
    print(f"wrote {REF_JSON} ({len(d)} digests)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
