"""Expert demonstrations: file format, validated loading and atomic saving.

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

Example:
  >>> demo = load("hopper", num_demos=1, obs_size=11, action_size=3)
  >>> targets = expert_next_states(demo)  # [T, 11]
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import io
import json
import os
import pathlib
import tempfile
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "FORMAT_VERSION",
    "Demo",
    "DemoError",
    "save",
    "load",
    "expert_next_states",
    "shipped",
]

FORMAT_VERSION = 1

# key -> (kind, ndim); kind "float" is stored float32, "bool" bool, "int" int64.
_SPEC: dict[str, tuple[str, int]] = {
    "obs": ("float", 2),
    "action": ("float", 2),
    "reward": ("float", 1),
    "next_obs": ("float", 2),
    "terminated": ("bool", 1),
    "truncated": ("bool", 1),
    "episode_start": ("int", 1),
    "episode_length": ("int", 1),
    "episode_return": ("float", 1),
    "init_qpos": ("float", 2),
    "init_qvel": ("float", 2),
}
_STEP_KEYS = ("obs", "action", "reward", "next_obs", "terminated", "truncated")
_EPISODE_KEYS = ("episode_start", "episode_length", "episode_return", "init_qpos", "init_qvel")
_DTYPES = {"float": np.float32, "bool": np.bool_, "int": np.int64}


class DemoError(ValueError):
    """A demo file or demo data is missing, malformed or does not fit the env."""


@dataclasses.dataclass(frozen=True, eq=False)
class Demo:
    """Selected expert episodes, concatenated along the step axis.

    Arrays are read-only numpy arrays with the dtypes of the file format.

    Attributes:
      obs: [T, obs_size] observations.
      action: [T, action_size] actions.
      reward: [T] rewards.
      next_obs: [T, obs_size] observations after each step.
      terminated: [T] true where the episode ended in a terminal state.
      truncated: [T] true where the episode was cut off (time limit).
      episode_start: [E] index of each episode's first step.
      episode_length: [E] number of steps of each episode.
      episode_return: [E] undiscounted return of each episode.
      init_qpos: [E, nq] initial simulator positions.
      init_qvel: [E, nv] initial simulator velocities.
      metadata: the JSON metadata of the file ({} when there is none).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode_start: np.ndarray
    episode_length: np.ndarray
    episode_return: np.ndarray
    init_qpos: np.ndarray
    init_qvel: np.ndarray
    metadata: dict = dataclasses.field(default_factory=dict)

    @property
    def num_episodes(self) -> int:
        """Number of episodes."""
        return int(self.episode_length.shape[0])

    @property
    def num_steps(self) -> int:
        """Total number of steps over all episodes."""
        return int(self.obs.shape[0])

    @property
    def obs_size(self) -> int:
        """Observation dimension."""
        return int(self.obs.shape[1])

    @property
    def action_size(self) -> int:
        """Action dimension."""
        return int(self.action.shape[1])

    def episode(self, i: int) -> dict[str, np.ndarray]:
        """Returns the arrays of one episode.

        Args:
          i: episode index; negative values count from the end.

        Returns:
          Dict with the per-step arrays ``obs, action, reward, next_obs,
          terminated, truncated``, the 1-D ``init_qpos, init_qvel`` and the
          scalar ``episode_return``; it can be passed back to :func:`save`.

        Raises:
          IndexError: if ``i`` is out of range.
        """
        n = self.num_episodes
        if not -n <= i < n:
            raise IndexError(f"episode {i} out of range; the demo has {n} episode(s)")
        i %= n
        lo = int(self.episode_start[i])
        hi = lo + int(self.episode_length[i])
        ep = {k: getattr(self, k)[lo:hi] for k in _STEP_KEYS}
        ep["init_qpos"] = self.init_qpos[i]
        ep["init_qvel"] = self.init_qvel[i]
        ep["episode_return"] = self.episode_return[i]
        return ep


def _regen_hint(env: str) -> str:
    return f"regenerate it with `python -m tdil_jax.expert --env {env} --collect 3`"


class _Checker:
    """Raises one-line DemoErrors that name the source and a fix."""

    def __init__(self, source: str, env: str, fix: str | None = None):
        self.source = source
        self.env = env
        self.fix = fix or _regen_hint(env)

    def fail(self, problem: str, fix: str | None = None) -> DemoError:
        msg = f"demo {self.source}: {problem}; {fix or self.fix}"
        return DemoError(" ".join(msg.split()))  # guarantee a single line

    def check(self, cond: Any, problem: str, fix: str | None = None) -> None:
        if not cond:
            raise self.fail(problem, fix)


def _cast(chk: _Checker, key: str, value: Any) -> np.ndarray:
    """Casts one array to its file dtype, checking kind and rank."""
    kind, ndim = _SPEC[key]
    arr = np.asarray(value)
    dt = arr.dtype
    if kind == "float":
        ok = dt.kind in "biuf"
    elif kind == "int":
        with np.errstate(invalid="ignore", over="ignore"):  # whole numbers a float64 holds exactly; no NaN/inf
            ok = dt.kind in "iu" or (dt.kind == "f" and bool(np.all(np.isfinite(arr) & (np.abs(arr) < 2.0**53)
                                                                    & (np.mod(arr, 1) == 0))))
    else:  # bool
        ok = dt.kind == "b" or (dt.kind in "iu" and bool(np.all((arr == 0) | (arr == 1))))
    chk.check(ok, f"key {key!r} has dtype {dt}, expected {np.dtype(_DTYPES[kind])}")
    chk.check(arr.ndim == ndim, f"key {key!r} has shape {arr.shape}, expected {ndim} dimension(s)")
    return np.ascontiguousarray(arr, dtype=_DTYPES[kind])


def _validate(
    chk: _Checker,
    raw: Mapping[str, Any],
    metadata: Mapping[str, Any],
    obs_size: int | None,
    action_size: int | None,
) -> dict[str, np.ndarray]:
    """Checks keys, dtypes, shapes, sizes, finiteness and continuity."""
    for key in _SPEC:
        chk.check(key in raw, f"key {key!r} missing")
    a = {key: _cast(chk, key, raw[key]) for key in _SPEC}

    t = a["obs"].shape[0]
    o = a["obs"].shape[1]
    e = a["episode_length"].shape[0]
    chk.check(t >= 1, "no steps ('obs' is empty)")
    chk.check(e >= 1, "no episodes ('episode_length' is empty)")
    expected = {
        "action": (t, None),
        "reward": (t,),
        "next_obs": (t, o),
        "terminated": (t,),
        "truncated": (t,),
        "episode_start": (e,),
        "episode_return": (e,),
        "init_qpos": (e, None),
        "init_qvel": (e, None),
    }
    for key, shape in expected.items():
        got = a[key].shape
        ok = all(want is None or want == g for want, g in zip(shape, got))
        want_str = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        chk.check(ok, f"key {key!r} has shape {list(got)}, expected {want_str} (T={t} steps, E={e} episodes)")

    starts, lengths = a["episode_start"], a["episode_length"]
    chk.check(np.all(lengths >= 1), f"episode_length has non-positive entries {lengths[lengths < 1][:5].tolist()}")
    want_starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    bad = np.nonzero(starts != want_starts)[0]
    if bad.size:
        i = int(bad[0])
        raise chk.fail(
            f"episodes are not contiguous: episode {i} starts at step {int(starts[i])}, "
            f"expected {int(want_starts[i])} (episode_start must be the running sum of episode_length)"
        )
    chk.check(
        int(lengths.sum()) == t,
        f"episode lengths sum to {int(lengths.sum())} but there are {t} steps",
    )

    for key, size, name in (("obs", obs_size, "obs_size"), ("action", action_size, "action_size")):
        have = a[key].shape[1]
        chk.check(
            size is None or have == int(size),
            f"{name} is {have} in the demo but env {chk.env!r} has {name} {size}",
            f"use a demo collected for this env or {_regen_hint(chk.env)}",
        )
    for key, have in (
        ("obs_size", o),
        ("action_size", a["action"].shape[1]),
        ("num_episodes", e),
    ):
        if key in metadata:
            chk.check(
                metadata[key] == have,
                f"metadata {key}={metadata[key]!r} but the arrays have {have} (stale or mismatched .json)",
            )

    for key, (kind, _) in _SPEC.items():
        if kind == "float" and not np.all(np.isfinite(a[key])):
            idx = np.argwhere(~np.isfinite(a[key]))[0].tolist()
            chk.check(False, f"key {key!r} has non-finite (NaN/inf) values (first at index {idx})")

    # obs[t + 1] == next_obs[t] for every t that is not the last step of its episode.
    inner = np.ones(t, bool)
    inner[starts + lengths - 1] = False
    mismatch = np.any(a["obs"][1:] != a["next_obs"][:-1], axis=1) & inner[:-1]
    if mismatch.any():
        step = int(np.argmax(mismatch))
        ep = int(np.searchsorted(starts, step, side="right") - 1)
        diff = float(np.max(np.abs(a["obs"][step + 1] - a["next_obs"][step])))
        chk.check(
            False,
            f"episode {ep} step {step - int(starts[ep])}: obs[t+1] != next_obs[t] "
            f"(max abs diff {diff:.3g}); the steps are not one continuous trajectory",
        )
    return a


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _to_demo(a: Mapping[str, np.ndarray], metadata: dict, num_episodes: int) -> Demo:
    end = int(a["episode_start"][num_episodes - 1] + a["episode_length"][num_episodes - 1])
    fields = {k: _readonly(a[k][:end].copy()) for k in _STEP_KEYS}
    fields.update({k: _readonly(a[k][:num_episodes].copy()) for k in _EPISODE_KEYS})
    return Demo(**fields, metadata=metadata)


# ----------------------------------------------------------------------------- saving


def _json_default(obj: Any) -> Any:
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
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON serializable")


def _atomic_write(path: pathlib.Path, write) -> None:
    """Calls ``write(fileobj)`` on a temp file beside ``path``, then renames it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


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
        init_qvel`` (missing init arrays are stored as empty). An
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
    chk = _Checker(f"to save at {npz_path}", str(env), fix="fix the data passed to tdil_jax.demos.save()")
    chk.check(isinstance(metadata, Mapping), f"metadata must be a dict, got {type(metadata).__name__}")
    chk.check(isinstance(env, str) and env, "metadata must contain 'env' (a non-empty str)")
    chk.check(len(episodes) >= 1, "no episodes given")

    cols: dict[str, list[np.ndarray]] = {k: [] for k in (*_STEP_KEYS, "init_qpos", "init_qvel")}
    lengths, returns = [], []
    for i, ep in enumerate(episodes):
        for k in _STEP_KEYS:
            chk.check(k in ep, f"episode {i} has no key {k!r}")
        n = int(np.shape(ep["obs"])[0]) if np.ndim(ep["obs"]) else 0
        chk.check(n >= 1, f"episode {i} has no steps")
        for k in _STEP_KEYS:
            chk.check(
                np.ndim(ep[k]) >= 1 and np.shape(ep[k])[0] == n,
                f"episode {i} key {k!r} has shape {np.shape(ep[k])}, expected {n} steps",
            )
            cols[k].append(np.asarray(ep[k]))
        for k in ("init_qpos", "init_qvel"):
            v = np.asarray(ep.get(k, np.zeros(0, np.float32)))
            chk.check(v.ndim == 1, f"episode {i} key {k!r} has shape {v.shape}, expected 1-D")
            cols[k].append(v)
        lengths.append(n)
        returns.append(float(np.sum(np.asarray(ep["reward"], np.float64))))
    for k in ("init_qpos", "init_qvel"):
        sizes = sorted({v.shape[0] for v in cols[k]})
        chk.check(len(sizes) == 1, f"{k!r} differs in length between episodes: {sizes}")

    lengths_arr = np.asarray(lengths, np.int64)
    raw = {k: np.concatenate(v) for k, v in cols.items() if k in _STEP_KEYS}
    raw["init_qpos"] = np.stack(cols["init_qpos"])
    raw["init_qvel"] = np.stack(cols["init_qvel"])
    raw["episode_start"] = np.concatenate([[0], np.cumsum(lengths_arr)[:-1]]).astype(np.int64)
    raw["episode_length"] = lengths_arr
    raw["episode_return"] = np.asarray(returns, np.float32)
    arrays = _validate(chk, raw, {}, None, None)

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
        meta_bytes = (json.dumps(meta, indent=2, default=_json_default) + "\n").encode()
    except (TypeError, ValueError) as err:
        raise chk.fail(f"metadata is not JSON serializable ({err})") from None

    npz_path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(npz_path, lambda f: np.savez_compressed(f, **arrays))
    _atomic_write(json_path, lambda f: f.write(meta_bytes))
    return npz_path, json_path


# ----------------------------------------------------------------------------- loading


def _read_array(chk: _Checker, data: bytes, what: str) -> np.ndarray:
    """Parses one .npy blob; never unpickles and never trusts the header's size."""
    fmt = np.lib.format
    bad = f"not a valid .npz demo file ({what} is corrupt or truncated)"
    pickled = f"{what} contains pickled objects; refusing to load (demos must hold plain numeric arrays)"
    try:
        bio = io.BytesIO(data)
        version = fmt.read_magic(bio)
        read_header = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}.get(version)
        if read_header is not None:
            shape, _, dtype = read_header(bio)
            if dtype.hasobject:
                raise chk.fail(pickled)
            if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > len(data) - bio.tell():
                raise chk.fail(bad)
        bio.seek(0)
        return fmt.read_array(bio, allow_pickle=False)
    except DemoError:
        raise
    except ValueError as err:
        if "pickle" in str(err).lower():
            raise chk.fail(pickled) from None
        raise chk.fail(f"{bad}: {err}") from None
    except (OSError, EOFError, TypeError, OverflowError, MemoryError) as err:
        raise chk.fail(f"{bad}: {err}") from None


def _read_npz(chk: _Checker, path: pathlib.Path) -> dict[str, np.ndarray]:
    """Reads every array of an .npz file without ever unpickling."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as err:
        raise chk.fail(f"cannot be read ({err.strerror or err})", "check the path and permissions") from None
    if head.startswith(b"\x93NUMPY"):
        _read_array(chk, path.read_bytes(), "the file")  # raises for pickled object arrays
        raise chk.fail("is a single .npy array, not a valid .npz demo file")
    if head[:1] == b"\x80":
        raise chk.fail("contains pickled objects; refusing to load (it is a pickle file, not an .npz)")
    bad = "not a valid .npz demo file (corrupt or truncated)"
    if not head.startswith(b"PK"):
        raise chk.fail(bad)
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                if name.endswith("/"):
                    continue
                key = name[:-4] if name.endswith(".npy") else name
                out[key] = _read_array(chk, zf.read(name), f"array {key!r}")
    except DemoError:
        raise
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, NotImplementedError) as err:
        raise chk.fail(f"{bad}: {err}") from None
    return out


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
    arg = os.fspath(path_or_env)
    p = pathlib.Path(arg).expanduser()
    candidates = [p, _npz_path(p)]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None and p.is_dir():
        raise DemoError(f"demo {p}: is a directory; pass the path of a .npz demo file")
    if found is not None:
        npz_path = _npz_path(found) if found.suffix == ".json" else found
        return _load_file(npz_path, arg, num_demos, obs_size, action_size, env=env)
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
    with importlib.resources.as_file(root / f"{name}.npz") as npz_path:
        json_res = root / f"{name}.json"
        if json_res.is_file():
            with importlib.resources.as_file(json_res) as jp:
                return _load_file(pathlib.Path(npz_path), name, num_demos, obs_size, action_size, jp, env=env)
        return _load_file(pathlib.Path(npz_path), name, num_demos, obs_size, action_size, None, env=env)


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
    chk = _Checker(str(npz_path), pathlib.Path(env_guess).stem)
    metadata: dict = {}
    if json_path is not None and pathlib.Path(json_path).is_file():
        try:
            metadata = json.loads(pathlib.Path(json_path).read_text())
        except (ValueError, UnicodeDecodeError) as err:
            raise chk.fail(f"metadata {json_path} is not valid JSON ({err})") from None
        chk.check(isinstance(metadata, dict), f"metadata {json_path} is not a JSON object")
        if isinstance(metadata.get("env"), str):
            chk = _Checker(str(npz_path), metadata["env"])
    if env is not None:
        chk = _Checker(str(npz_path), env)
    raw = _read_npz(chk, npz_path)
    arrays = _validate(chk, raw, metadata, obs_size, action_size)
    e = int(arrays["episode_length"].shape[0])
    valid = isinstance(num_demos, (int, np.integer)) and not isinstance(num_demos, bool)
    chk.check(
        valid and 1 <= num_demos <= e,
        f"num_demos={num_demos!r} but the demo has {e} episode(s) available",
        f"pass 1 <= num_demos <= {e} or collect more episodes with "
        f"`python -m tdil_jax.expert --env {chk.env} --collect N`",
    )
    return _to_demo(arrays, metadata, int(num_demos))


def expert_next_states(demo: Demo) -> np.ndarray:
    """Returns the expert next states s^e_1..s^e_T used by the TDIL reward.

    Args:
      demo: a loaded demo.

    Returns:
      float32 array [num_steps, obs_size] of ``next_obs`` of all selected steps.
    """
    return np.asarray(demo.next_obs, dtype=np.float32)
