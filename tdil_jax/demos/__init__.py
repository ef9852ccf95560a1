"""Expert demonstrations: the `Demo` type, validated loading (`load`, `load_for` a config),
atomic saving (`save`) and the shipped demos (`shipped`). The format's checks live in
`schema.py`, the byte-level .npz reader in `npz.py`, the `Demo` type in `demo.py`.

A demo is a pair of files with the same stem, ``<name>.npz`` (arrays, written
with :func:`numpy.savez_compressed`, never pickled objects) and
``<name>.json`` (metadata). Shipped demos live in this package directory as
``tdil_jax/demos/<env>.npz`` and are found with :mod:`importlib.resources`.

npz keys; all steps of all episodes are concatenated along axis 0 (``T``
steps, ``E`` episodes):

* ``obs`` float32 [T, obs_size], ``action`` float32 [T, action_size],
  ``reward`` float32 [T], ``next_obs`` float32 [T, obs_size],
  ``terminated`` bool [T], ``truncated`` bool [T]
* ``episode_start`` int64 [E], ``episode_length`` int64 [E],
  ``episode_return`` float32 [E]
* ``init_qpos`` float32 [E, nq], ``init_qvel`` float32 [E, nv] (initial
  simulator state of each episode; nq/nv may be 0)
* ``init_task`` float32 [E, m] (optional; what the env's reset draws beyond the
  simulator state, e.g. the door's position, ``env.task_params``; m = 0 for most envs)

Example:
  >>> demo = load("hopper", num_demos=1, obs_size=11, action_size=3)
  >>> targets = expert_next_states(demo)  # [T, 11]
"""

from __future__ import annotations

import contextlib
import importlib.resources
import json
import os
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tdil_jax import io
from tdil_jax.demos.npz import read_npz
from tdil_jax.demos.demo import Demo, _to_demo, expert_next_states
from tdil_jax.demos.schema import INIT_KEYS, STEP_KEYS, Checker, DemoError, validate

__all__ = [
    "FORMAT_VERSION",
    "Demo",
    "DemoError",
    "save",
    "load",
    "load_for",
    "expert_next_states",
    "shipped",
]

FORMAT_VERSION = 1


# ----------------------------------------------------------------------------- saving


def _npz_path(path: str | os.PathLike) -> pathlib.Path:
    p = pathlib.Path(path)
    if p.suffix == ".json":
        p = p.with_suffix("")
    return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")


def save(
    path: str | os.PathLike,
    episodes: Sequence[Mapping[str, Any]],
    metadata: Mapping[str, Any],
) -> tuple[pathlib.Path, pathlib.Path]:
    """Validates episodes and writes them atomically as ``.npz`` + ``.json``.

    Both files are written to a temp file in the target directory and moved
    into place with :func:`os.replace` (the JSON last), so an interrupted save
    never leaves a half-written demo.

    Args:
      path: target path, with or without the ``.npz`` suffix.
      episodes: one dict per episode with per-step arrays ``obs, action,
        reward, next_obs, terminated, truncated`` and 1-D ``init_qpos,
        init_qvel, init_task`` (missing init arrays are stored as empty). An
        ``episode_return`` entry is ignored; returns are recomputed.
      metadata: must contain ``env`` (str); ``env_kwargs`` defaults to {}.
        Free-form entries (training steps, wall clock, config, versions) are
        kept. ``obs_size, action_size, num_episodes, num_steps,
        episode_returns, episode_lengths, format_version`` are computed.

    Returns:
      ``(npz_path, json_path)``.

    Raises:
      DemoError: if the episodes or metadata are malformed.
    """
    npz_path = _npz_path(path)
    json_path = npz_path.with_suffix(".json")
    env = metadata.get("env") if isinstance(metadata, Mapping) else None
    chk = Checker(f"to save at {npz_path}", str(env), fix="fix the data passed to tdil_jax.demos.save()")
    chk.check(isinstance(metadata, Mapping), f"metadata must be a dict, got {type(metadata).__name__}")
    chk.check(isinstance(env, str) and env, "metadata must contain 'env' (a non-empty str)")
    chk.check(len(episodes) >= 1, "no episodes given")

    cols: dict[str, list[np.ndarray]] = {k: [] for k in (*STEP_KEYS, *INIT_KEYS)}
    lengths, returns = [], []
    for i, ep in enumerate(episodes):
        for k in STEP_KEYS:
            chk.check(k in ep, f"episode {i} has no key {k!r}")
        n = int(np.shape(ep["obs"])[0]) if np.ndim(ep["obs"]) else 0
        chk.check(n >= 1, f"episode {i} has no steps")
        for k in STEP_KEYS:
            chk.check(
                np.ndim(ep[k]) >= 1 and np.shape(ep[k])[0] == n,
                f"episode {i} key {k!r} has shape {np.shape(ep[k])}, expected {n} steps",
            )
            cols[k].append(np.asarray(ep[k]))
        for k in INIT_KEYS:
            v = np.asarray(ep.get(k, np.zeros(0, np.float32)))
            chk.check(v.ndim == 1, f"episode {i} key {k!r} has shape {v.shape}, expected 1-D")
            cols[k].append(v)
        lengths.append(n)
        returns.append(float(np.sum(np.asarray(ep["reward"], np.float64))))
    for k in INIT_KEYS:
        sizes = sorted({v.shape[0] for v in cols[k]})
        chk.check(len(sizes) == 1, f"{k!r} differs in length between episodes: {sizes}")

    lengths_arr = np.asarray(lengths, np.int64)
    raw = {k: np.concatenate(v) for k, v in cols.items() if k in STEP_KEYS}
    raw.update({k: np.stack(cols[k]) for k in INIT_KEYS})
    raw["episode_start"] = np.concatenate([[0], np.cumsum(lengths_arr)[:-1]]).astype(np.int64)
    raw["episode_length"] = lengths_arr
    raw["episode_return"] = np.asarray(returns, np.float32)
    arrays = validate(chk, raw, {}, None, None)

    meta = dict(metadata)
    meta.setdefault("env_kwargs", {})
    meta.update(
        obs_size=int(arrays["obs"].shape[1]),
        action_size=int(arrays["action"].shape[1]),
        num_episodes=len(lengths),
        num_steps=int(lengths_arr.sum()),
        episode_returns=[float(r) for r in arrays["episode_return"]],
        episode_lengths=[int(n) for n in lengths],
        format_version=FORMAT_VERSION,
    )
    try:
        meta_text = io.to_json(meta, sort_keys=False)
    except (TypeError, ValueError) as err:
        raise chk.fail(f"metadata is not JSON serializable ({err})") from None

    if arrays["init_task"].shape[1] == 0:  # most envs: files stay as they were before init_task
        arrays = {k: v for k, v in arrays.items() if k != "init_task"}
    with io.atomic_open(npz_path) as f:
        np.savez_compressed(f, **arrays)
    io.write_text(json_path, meta_text)
    return npz_path, json_path


# ----------------------------------------------------------------------------- loading


def _shipped_dir():
    return importlib.resources.files(__name__)


def shipped() -> list[str]:
    """Returns the names of envs with a demo shipped in this package."""
    names = []
    for entry in _shipped_dir().iterdir():
        if entry.name.endswith(".npz") and not entry.name.startswith("."):
            names.append(entry.name[: -len(".npz")])
    return sorted(names)


def _looks_like_path(s: str) -> bool:
    return os.sep in s or "/" in s or s.endswith((".npz", ".json")) or s.startswith(("~", "."))


def load(
    path_or_env: str | os.PathLike,
    num_demos: int = 1,
    *,
    obs_size: int | None = None,
    action_size: int | None = None,
    env: str | None = None,
) -> Demo:
    """Loads and validates a demo; returns its first ``num_demos`` episodes.

    Args:
      path_or_env: path of a demo file (with or without ``.npz``) or the name
        of an env with a shipped demo (see :func:`shipped`; the name is
        tried as given, then lower-cased).
      num_demos: number of episodes to return, from the first one.
      obs_size: if given, the demo's observation size must equal it.
      action_size: if given, the demo's action size must equal it.
      env: if given, the env the demo is loaded for; error messages name it
        (otherwise the env is taken from the metadata or the file name).

    Returns:
      The selected episodes as a :class:`Demo`; ``metadata`` is the JSON
      beside the file, or {} when there is none.

    Raises:
      DemoError: with a one-line message naming the problem and the fix.
    """
    with _demo_files(path_or_env) as (npz_path, env_guess, json_path):
        return _load_file(npz_path, env_guess, num_demos, obs_size, action_size, json_path, env=env)


@contextlib.contextmanager
def _demo_files(path_or_env: str | os.PathLike):
    """(the .npz path, the env name it suggests, its metadata JSON: a path, None for none, or
    _NO_JSON for "beside the .npz") of a demo path or a shipped demo's env name; the shipped
    files stay readable while the context is open."""
    arg = os.fspath(path_or_env)
    p = pathlib.Path(arg).expanduser()
    found = next((c for c in (p, _npz_path(p)) if c.is_file()), None)
    if found is None and p.is_dir():
        raise DemoError(f"demo {p}: is a directory; pass the path of a .npz demo file")
    if found is not None:
        yield (_npz_path(found) if found.suffix == ".json" else found), arg, _NO_JSON
        return
    if not isinstance(path_or_env, str) or _looks_like_path(arg):
        raise DemoError(
            f"demo {p}: file does not exist; check the path or make one with "
            f"`python -m tdil_jax.expert --env ENV --collect 3`"
        )
    names = shipped()
    name = arg if arg in names else arg.lower()
    if name not in names:
        raise DemoError(
            f"no shipped demo for env {arg!r} (shipped: {', '.join(names) or 'none'}); "
            f"make one with `python -m tdil_jax.expert --env {arg} --collect 3` and pass its path"
        )
    root = _shipped_dir()
    json_res = root / f"{name}.json"
    with contextlib.ExitStack() as stack:
        npz_path = pathlib.Path(stack.enter_context(importlib.resources.as_file(root / f"{name}.npz")))
        json_path = stack.enter_context(importlib.resources.as_file(json_res)) if json_res.is_file() else None
        yield npz_path, name, json_path


def load_for(cfg):
    """The demo a run of `cfg` imitates: ``cfg.demo`` (or the one shipped for ``cfg.env``),
    its first ``cfg.num_demos`` episodes, checked against the env's sizes.

    Returns:
      ``(env, demo)``: the env built for the check, so callers need not build it again.
    """
    from tdil_jax.envs import BatchedEnv, task_env  # deferred: the format itself needs no JAX

    env = task_env(cfg)
    b = BatchedEnv(env, 1, cfg.episode_length)
    demo = load(cfg.demo or cfg.env, cfg.num_demos, obs_size=b.obs_size, action_size=b.action_size,
                env=cfg.env)
    return env, demo


_NO_JSON = object()


def _load_file(
    npz_path: pathlib.Path,
    env_guess: str,
    num_demos: int,
    obs_size: int | None,
    action_size: int | None,
    json_path: Any = _NO_JSON,
    env: str | None = None,
) -> Demo:
    if json_path is _NO_JSON:
        json_path = npz_path.with_suffix(".json")
    chk = Checker(str(npz_path), pathlib.Path(env_guess).stem)
    metadata: dict = {}
    if json_path is not None and pathlib.Path(json_path).is_file():
        try:
            metadata = json.loads(pathlib.Path(json_path).read_text())
        except (ValueError, UnicodeDecodeError) as err:
            raise chk.fail(f"metadata {json_path} is not valid JSON ({err})") from None
        chk.check(isinstance(metadata, dict), f"metadata {json_path} is not a JSON object")
        if isinstance(metadata.get("env"), str):
            chk = Checker(str(npz_path), metadata["env"])
    if env is not None:
        chk = Checker(str(npz_path), env)
    raw = read_npz(chk, npz_path)
    arrays = validate(chk, raw, metadata, obs_size, action_size)
    e = int(arrays["episode_length"].shape[0])
    valid = isinstance(num_demos, (int, np.integer)) and not isinstance(num_demos, bool)
    chk.check(
        valid and 1 <= num_demos <= e,
        f"num_demos={num_demos!r} but the demo has {e} episode(s) available",
        f"pass 1 <= num_demos <= {e} or collect more episodes with "
        f"`python -m tdil_jax.expert --env {chk.env} --collect N`",
    )
    return _to_demo(arrays, metadata, int(num_demos))
