"""The demo file format's arrays (key -> dtype kind and rank) and their validation: keys,
dtypes, shapes, sizes against the env, finiteness and trajectory continuity. Every problem
is one `DemoError` line that names the source and a fix."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

# key -> (kind, ndim); kind "float" is stored float32, "bool" bool, "int" int64.
SPEC: dict[str, tuple[str, int]] = {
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
    "init_task": ("float", 2),
}
# Keys a file may lack (older files): key -> its value for E episodes.
OPTIONAL = {"init_task": lambda e: np.zeros((e, 0), np.float32)}
STEP_KEYS = ("obs", "action", "reward", "next_obs", "terminated", "truncated")
INIT_KEYS = ("init_qpos", "init_qvel", "init_task")
EPISODE_KEYS = ("episode_start", "episode_length", "episode_return", *INIT_KEYS)
DTYPES = {"float": np.float32, "bool": np.bool_, "int": np.int64}



class DemoError(ValueError):
    """A demo file or demo data is missing, malformed or does not fit the env."""


def regen_hint(env: str) -> str:
    return f"regenerate it with `python -m tdil_jax.expert --env {env} --collect 3`"


class Checker:
    """Raises one-line DemoErrors that name the source and a fix."""

    def __init__(self, source: str, env: str, fix: str | None = None):
        self.source = source
        self.env = env
        self.fix = fix or regen_hint(env)

    def fail(self, problem: str, fix: str | None = None) -> DemoError:
        msg = f"demo {self.source}: {problem}; {fix or self.fix}"
        return DemoError(" ".join(msg.split()))  # guarantee a single line

    def check(self, cond: Any, problem: str, fix: str | None = None) -> None:
        if not cond:
            raise self.fail(problem, fix)


def _cast(chk: Checker, key: str, value: Any) -> np.ndarray:
    """Casts one array to its file dtype, checking kind and rank."""
    kind, ndim = SPEC[key]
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
    chk.check(ok, f"key {key!r} has dtype {dt}, expected {np.dtype(DTYPES[kind])}")
    chk.check(arr.ndim == ndim, f"key {key!r} has shape {arr.shape}, expected {ndim} dimension(s)")
    return np.ascontiguousarray(arr, dtype=DTYPES[kind])


def validate(
    chk: Checker,
    raw: Mapping[str, Any],
    metadata: Mapping[str, Any],
    obs_size: int | None,
    action_size: int | None,
) -> dict[str, np.ndarray]:
    """Checks keys, dtypes, shapes, sizes, finiteness and continuity."""
    for key in SPEC:
        chk.check(key in raw or key in OPTIONAL, f"key {key!r} missing")
    a = {key: _cast(chk, key, raw[key]) for key in SPEC if key in raw}

    t = a["obs"].shape[0]
    o = a["obs"].shape[1]
    e = a["episode_length"].shape[0]
    chk.check(t >= 1, "no steps ('obs' is empty)")
    chk.check(e >= 1, "no episodes ('episode_length' is empty)")
    for key, default in OPTIONAL.items():
        a.setdefault(key, default(e))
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
        "init_task": (e, None),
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
            f"use a demo collected for this env or {regen_hint(chk.env)}",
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

    for key, (kind, _) in SPEC.items():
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
