"""Single-run streams at tiny sizes, saved once as a reference for restructures that must not
change behaviour (issue 18): TDIL (tdil+bc) and the plain SAC expert trainer on `point`,
two chunks each through the host loop. A stream is the final train state's every leaf and
every evaluation row (train metrics and the eval row: return, normalised return, relative
reward), wall-clock times left out.

    PYTHONPATH=$PWD python tests/reference_streams.py     # rewrites tests/data/streams_ref.*

Inputs are pinned here: the demo is tests/data/streams_demo.npz and each config is rebuilt
from its full field dict in streams_ref.json, so preset changes do not move the reference.
Only public, stable entry points are called (train.run_tdil, loop.run, make_sac_trainer).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

DATA = Path(__file__).parent / "data"
DEMO = DATA / "streams_demo.npz"
REF_NPZ = DATA / "streams_ref.npz"
REF_JSON = DATA / "streams_ref.json"

# The tiny sizes of both streams (two 40-step chunks, evaluated after each).
TINY = dict(num_envs=4, updates_per_env_step=1.0, chunk_env_steps=40, eval_every=40, warmup_steps=32,
            total_env_steps=112, batch_size=16, buffer_size=512, hidden_sizes=(16, 16),
            disc_hidden_sizes=(16, 16), eval_episodes=2, episode_length=20, checkpoint_every=40,
            keep_checkpoints=1)
# name -> config overrides; "sac" is the plain SAC expert trainer on the env's reward
STREAMS = {"tdil+bc": dict(TINY, algo="tdil", variant="tdil+bc"), "sac": dict(TINY)}


def make_demo(path: Path) -> None:
    """Two episodes of a scripted expert on point (move straight to the goal)."""
    import jax.numpy as jnp

    from tdil_jax import demos
    from tdil_jax.envs import make_env
    from tdil_jax.rollout import collect_episodes

    env = make_env("point")
    policy = lambda params, obs: jnp.clip((jnp.asarray([1.0, 1.0]) - obs) * 5.0, -1.0, 1.0)
    eps = collect_episodes(env, policy, None, [jax.random.PRNGKey(i) for i in range(2)], 20)
    demos.save(path, eps, {"env": "point"})


def configs(saved: dict | None = None) -> dict:
    """name -> Config: from the pinned field dicts of the reference when given, else from STREAMS."""
    from tdil_jax.config import make_config

    if saved is not None:
        return {k: make_config(v["env"], {f: x for f, x in v.items() if f != "env"}) for k, v in saved.items()}
    return {k: make_config("point", v) for k, v in STREAMS.items()}


def flat(prefix: str, tree) -> dict:
    """Leaves of `tree` keyed by their path."""
    leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]
    return {prefix + jax.tree_util.keystr(p): np.asarray(x) for p, x in leaves}


# JSON files of a run directory whose bytes are deterministic (no wall-clock times)
RUN_FILES = ("config.json", "selection.json")


def run_streams(cfgs: dict, out_root: Path) -> tuple[dict, dict]:
    """(name -> {key: array}, name -> {file: text}): the final state's leaves and the eval rows
    of each stream, and the deterministic JSON files of its run directory."""
    from tdil_jax import demos, loop, train
    from tdil_jax.envs import make_env
    from tdil_jax.trainer import make_sac_trainer

    out, files = {}, {}
    for name, cfg in cfgs.items():
        if name != "sac":
            demo = demos.load(DEMO, cfg.num_demos, obs_size=2, action_size=2)
            res, _ = train.run_tdil(cfg, out_root / name, quiet=True, env_and_demo=(make_env(cfg.env), demo))
        else:
            res = loop.run(make_sac_trainer(cfg), out_root / name, quiet=True)
        arrays = flat("state", res.state)
        for i, row in enumerate(res.history):
            arrays.update({f"row{i}/{k}": np.asarray(v) for k, v in row.items() if k != "time_s"})
        out[name] = arrays
        files[name] = {f: (out_root / name / f).read_text() for f in RUN_FILES}
    return out, files


def main() -> int:
    DATA.mkdir(exist_ok=True)
    if not DEMO.exists():
        make_demo(DEMO)
    cfgs = configs()
    with tempfile.TemporaryDirectory() as tmp:
        streams, files = run_streams(cfgs, Path(tmp))
    np.savez_compressed(REF_NPZ, **{f"{name}|{k}": v for name, a in streams.items() for k, v in a.items()})
    REF_JSON.write_text(json.dumps({"configs": {k: c.to_dict() for k, c in cfgs.items()}, "files": files},
                                   indent=2, sort_keys=True) + "\n")
    n = sum(len(a) for a in streams.values())
    print(f"wrote {REF_NPZ} ({n} arrays, {REF_NPZ.stat().st_size} bytes) and {REF_JSON}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
