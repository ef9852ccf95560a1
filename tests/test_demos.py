"""Tests for tdil_jax.demos: format round trip and validation errors."""

import io
import json
import os
import pathlib
import pickle
import zipfile

import numpy as np
import pytest

from tdil_jax import demos
from tdil_jax.demos import DemoError

OBS, ACT, NQ, NV = 4, 2, 3, 2
LENGTHS = (5, 7, 6)


def _episode(rng, length):
    states = rng.standard_normal((length + 1, OBS)).astype(np.float32)
    terminated = np.zeros(length, bool)
    terminated[-1] = True
    return {
        "obs": states[:-1],
        "action": rng.uniform(-1, 1, (length, ACT)).astype(np.float32),
        "reward": rng.standard_normal(length).astype(np.float32),
        "next_obs": states[1:],
        "terminated": terminated,
        "truncated": np.zeros(length, bool),
        "init_qpos": rng.standard_normal(NQ).astype(np.float32),
        "init_qvel": rng.standard_normal(NV).astype(np.float32),
    }


@pytest.fixture
def episodes():
    rng = np.random.default_rng(0)
    return [_episode(rng, n) for n in LENGTHS]


@pytest.fixture
def demo_path(tmp_path, episodes):
    npz, _ = demos.save(tmp_path / "toy.npz", episodes, {"env": "toy", "train_steps": 123})
    return npz


def _arrays(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _rewrite(path, **changes):
    """Rewrites the npz at ``path`` with some arrays replaced (None drops a key)."""
    arrays = _arrays(path)
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    np.savez_compressed(path, **arrays)


def _raises(match, fn, *args, **kwargs):
    with pytest.raises(DemoError, match=match) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


_UNPICKLED = []


def _record_unpickle(tag):
    _UNPICKLED.append(tag)
    return tag


class _Booby:
    """Unpickling this object calls _record_unpickle."""

    def __reduce__(self):
        return (_record_unpickle, ("unpickled",))


def _object_array():
    arr = np.empty(2, dtype=object)
    arr[0] = _Booby()
    arr[1] = {"x": 1}
    return arr


# ----------------------------------------------------------------------------- round trip


def test_round_trip(demo_path, episodes):
    demo = demos.load(demo_path, num_demos=3, obs_size=OBS, action_size=ACT)
    for key in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        want = np.concatenate([ep[key] for ep in episodes])
        np.testing.assert_array_equal(getattr(demo, key), want)
        assert getattr(demo, key).dtype == want.dtype
    np.testing.assert_array_equal(demo.init_qpos, np.stack([ep["init_qpos"] for ep in episodes]))
    np.testing.assert_array_equal(demo.init_qvel, np.stack([ep["init_qvel"] for ep in episodes]))
    np.testing.assert_array_equal(demo.episode_length, LENGTHS)
    np.testing.assert_array_equal(demo.episode_start, [0, 5, 12])
    assert demo.episode_start.dtype == np.int64 and demo.episode_length.dtype == np.int64
    returns = [float(np.sum(ep["reward"], dtype=np.float64)) for ep in episodes]
    np.testing.assert_allclose(demo.episode_return, returns, rtol=1e-6)
    assert demo.episode_return.dtype == np.float32

    assert (demo.num_episodes, demo.num_steps, demo.obs_size, demo.action_size) == (3, 18, OBS, ACT)
    for i, ep in enumerate(episodes):
        got = demo.episode(i)
        for key, value in ep.items():
            np.testing.assert_array_equal(got[key], value)
    np.testing.assert_array_equal(demo.episode(-1)["obs"], episodes[-1]["obs"])
    with pytest.raises(IndexError):
        demo.episode(3)
    with pytest.raises(ValueError):
        demo.obs[0, 0] = 1.0  # read-only

    meta = demo.metadata
    assert meta["env"] == "toy" and meta["train_steps"] == 123 and meta["env_kwargs"] == {}
    assert meta["obs_size"] == OBS and meta["action_size"] == ACT and meta["num_episodes"] == 3
    assert meta["format_version"] == 1
    np.testing.assert_allclose(meta["episode_returns"], returns, rtol=1e-6)
    assert json.loads(demo_path.with_suffix(".json").read_text()) == meta

    np.testing.assert_array_equal(demos.expert_next_states(demo), demo.next_obs)
    assert demos.expert_next_states(demo).shape == (18, OBS)


def test_save_episode_round_trip_and_json_types(tmp_path, episodes):
    meta = {"env": "toy", "env_kwargs": {"x": 1}, "lr": np.float32(0.5), "path": pathlib.Path("/a")}
    npz, js = demos.save(tmp_path / "sub" / "toy", episodes, meta)
    assert npz == tmp_path / "sub" / "toy.npz" and js == tmp_path / "sub" / "toy.json"
    demo = demos.load(str(tmp_path / "sub" / "toy"), num_demos=3)  # path without .npz
    assert demo.metadata["lr"] == 0.5 and demo.metadata["path"] == "/a"
    again, _ = demos.save(tmp_path / "copy", [demo.episode(i) for i in range(3)], demo.metadata)
    np.testing.assert_array_equal(demos.load(again, 3).obs, demo.obs)


def test_num_demos_selects_first_episode(demo_path, episodes):
    demo = demos.load(demo_path)  # default num_demos=1
    assert demo.num_episodes == 1 and demo.num_steps == LENGTHS[0]
    np.testing.assert_array_equal(demo.obs, episodes[0]["obs"])
    np.testing.assert_array_equal(demos.expert_next_states(demo), episodes[0]["next_obs"])
    assert demo.init_qpos.shape == (1, NQ) and demo.init_qvel.shape == (1, NV)
    assert demos.load(demo_path, num_demos=2).num_steps == LENGTHS[0] + LENGTHS[1]


def test_missing_json_gives_empty_metadata(demo_path):
    demo_path.with_suffix(".json").unlink()
    assert demos.load(demo_path).metadata == {}


def test_zero_size_qpos(tmp_path, episodes):
    for ep in episodes:
        ep["init_qpos"] = np.zeros(0, np.float32)
        del ep["init_qvel"]
    npz, _ = demos.save(tmp_path / "d", episodes, {"env": "grid"})
    demo = demos.load(npz, 3)
    assert demo.init_qpos.shape == (3, 0) and demo.init_qvel.shape == (3, 0)
    assert demo.init_task.shape == (3, 0)


def test_init_task_is_kept_and_optional_in_older_files(tmp_path, episodes):
    """`init_task` (what a reset draws beyond qpos/qvel) round-trips; a file written before it
    existed loads with an empty one; one row per episode is required."""
    for i, ep in enumerate(episodes):
        ep["init_task"] = np.full(3, i, np.float32)
    npz, _ = demos.save(tmp_path / "d", episodes, {"env": "door"})
    np.testing.assert_array_equal(demos.load(npz, 3).init_task, np.repeat(np.arange(3.0), 3).reshape(3, 3))
    arrays = dict(np.load(npz))
    np.savez(tmp_path / "old.npz", **{k: v for k, v in arrays.items() if k != "init_task"})
    assert demos.load(tmp_path / "old.npz", 3).init_task.shape == (3, 0)
    np.savez(tmp_path / "bad.npz", **{**arrays, "init_task": arrays["init_task"][:2]})
    with pytest.raises(demos.DemoError, match="'init_task' has shape"):
        demos.load(tmp_path / "bad.npz")


# ----------------------------------------------------------------------------- loading from the package


def test_load_by_env_name_from_shipped_dir(tmp_path, episodes, monkeypatch):
    pkg = tmp_path / "pkg"
    demos.save(pkg / "toy", episodes, {"env": "toy"})
    monkeypatch.setattr(demos, "_shipped_dir", lambda: pkg)
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    assert demos.shipped() == ["toy"]
    demo = demos.load("toy", 2)
    assert demo.num_episodes == 2 and demo.metadata["env"] == "toy"


def test_unknown_env_lists_shipped_names(tmp_path, episodes, monkeypatch):
    pkg = tmp_path / "pkg"
    demos.save(pkg / "hopper", episodes, {"env": "hopper"})
    demos.save(pkg / "walker2d", episodes, {"env": "walker2d"})
    monkeypatch.setattr(demos, "_shipped_dir", lambda: pkg)
    monkeypatch.chdir(tmp_path)
    msg = _raises(r"no shipped demo for env 'cheetah'.*shipped: hopper, walker2d", demos.load, "cheetah")
    assert "python -m tdil_jax.expert --env cheetah --collect 3" in msg


def test_real_shipped_listing_is_a_list():
    names = demos.shipped()
    assert isinstance(names, list) and all(isinstance(n, str) for n in names)
    _raises(r"no shipped demo for env 'no_such_env_x'", demos.load, "no_such_env_x")


def test_nonexistent_path(tmp_path):
    _raises(r"nope\.npz: file does not exist", demos.load, tmp_path / "nope.npz")
    _raises(r"file does not exist", demos.load, str(tmp_path / "nope"))


# ----------------------------------------------------------------------------- corrupt and unsafe files


def test_npy_object_array_renamed_npz_rejected_without_unpickling(tmp_path):
    path = tmp_path / "evil.npz"
    with open(path, "wb") as f:
        np.save(f, _object_array(), allow_pickle=True)
    _UNPICKLED.clear()
    _raises(r"evil\.npz: .*contains pickled objects; refusing to load", demos.load, path)
    assert _UNPICKLED == []


def test_npz_with_object_array_rejected_without_unpickling(tmp_path, demo_path):
    arrays = _arrays(demo_path)
    arrays["obs"] = _object_array()
    np.savez(demo_path, allow_pickle=True, **arrays)
    _UNPICKLED.clear()
    _raises(r"array 'obs' contains pickled objects; refusing to load", demos.load, demo_path)
    assert _UNPICKLED == []


def test_raw_pickle_rejected_without_unpickling(tmp_path):
    path = tmp_path / "p.npz"
    path.write_bytes(pickle.dumps(_Booby()))
    _UNPICKLED.clear()
    _raises(r"contains pickled objects; refusing to load", demos.load, path)
    assert _UNPICKLED == []


def test_truncated_file_rejected(demo_path):
    data = demo_path.read_bytes()
    demo_path.write_bytes(data[: len(data) // 2])
    _raises(r"not a valid \.npz demo file.*corrupt or truncated", demos.load, demo_path)


def test_lying_header_rejected_without_huge_allocation(demo_path):
    arrays = _arrays(demo_path)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False, "shape": (10**12, 4)})
    buf.write(b"\0" * 64)
    with zipfile.ZipFile(demo_path, "w") as zf:
        for k, v in arrays.items():
            if k != "obs":
                with zf.open(k + ".npy", "w") as f:
                    np.save(f, v)
        zf.writestr("obs.npy", buf.getvalue())
    _raises(r"not a valid \.npz demo file \(array 'obs' is corrupt or truncated\)", demos.load, demo_path)


def test_garbage_and_plain_npy_rejected(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_text("hello, not a zip\n")
    _raises(r"not a valid \.npz demo file.*corrupt or truncated", demos.load, junk)
    npy = tmp_path / "plain.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros(3))
    _raises(r"single \.npy array, not a valid \.npz", demos.load, npy)


def test_invalid_json_rejected(demo_path):
    demo_path.with_suffix(".json").write_text("{not json")
    _raises(r"toy\.json is not valid JSON", demos.load, demo_path)


def test_stale_json_rejected(demo_path):
    js = demo_path.with_suffix(".json")
    meta = json.loads(js.read_text())
    meta["num_episodes"] = 5
    js.write_text(json.dumps(meta))
    _raises(r"metadata num_episodes=5 but the arrays have 3", demos.load, demo_path)


# ----------------------------------------------------------------------------- content validation


def test_wrong_obs_size(demo_path):
    msg = _raises(r"obs_size is 4 in the demo but env 'toy' has obs_size 11", demos.load, demo_path, obs_size=11)
    assert "--env toy" in msg


def test_wrong_action_size(demo_path):
    _raises(r"action_size is 2 in the demo but env 'toy' has action_size 3", demos.load, demo_path, action_size=3)


@pytest.mark.parametrize("key", ["obs", "action"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rejected(demo_path, key, bad):
    arr = _arrays(demo_path)[key].copy()
    arr[3, 1] = bad
    _rewrite(demo_path, **{key: arr})
    _raises(rf"key '{key}' has non-finite \(NaN/inf\) values \(first at index \[3, 1\]\)", demos.load, demo_path)


def test_save_rejects_non_finite(tmp_path, episodes):
    episodes[1]["reward"][2] = np.nan
    _raises(r"key 'reward' has non-finite", demos.save, tmp_path / "d", episodes, {"env": "toy"})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("key", ["next_obs", "episode_start", "init_qvel"])
def test_missing_key(demo_path, key):
    _rewrite(demo_path, **{key: None})
    msg = _raises(rf"key '{key}' missing; regenerate it with", demos.load, demo_path)
    assert "python -m tdil_jax.expert --env toy --collect 3" in msg


def test_inconsistent_shapes(demo_path):
    _rewrite(demo_path, reward=np.zeros(17, np.float32))
    _raises(r"key 'reward' has shape \[17\], expected \[18\]", demos.load, demo_path)


def test_bad_dtype(demo_path):
    _rewrite(demo_path, obs=np.full((18, OBS), "a"))
    _raises(r"key 'obs' has dtype <U1, expected float32", demos.load, demo_path)


def test_non_contiguous_episodes(demo_path):
    _rewrite(demo_path, episode_start=np.array([0, 4, 12]))
    _raises(r"episodes are not contiguous: episode 1 starts at step 4, expected 5", demos.load, demo_path)
    _rewrite(demo_path, episode_start=np.array([0, 5, 12]), episode_length=np.array([5, 7, 5]))
    _raises(r"episode lengths sum to 17 but there are 18 steps", demos.load, demo_path)


def test_broken_continuity(demo_path):
    next_obs = _arrays(demo_path)["next_obs"].copy()
    next_obs[5 + 2, 0] += 1.0  # episode 1, step 2
    _rewrite(demo_path, next_obs=next_obs)
    _raises(r"episode 1 step 2: obs\[t\+1\] != next_obs\[t\]", demos.load, demo_path)


@pytest.mark.parametrize("n", [0, 4, -1])
def test_num_demos_out_of_range(demo_path, n):
    _raises(rf"num_demos={n} but the demo has 3 episode\(s\) available", demos.load, demo_path, num_demos=n)


# ----------------------------------------------------------------------------- atomic save


def test_atomic_save_leaves_no_temp_files(tmp_path, episodes):
    demos.save(tmp_path / "d.npz", episodes, {"env": "toy"})
    demos.save(tmp_path / "d.npz", episodes[:1], {"env": "toy"})  # overwrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json", "d.npz"]
    assert demos.load(tmp_path / "d.npz").metadata["num_episodes"] == 1


def test_failed_save_keeps_old_demo(tmp_path, episodes, monkeypatch):
    demos.save(tmp_path / "d", episodes, {"env": "toy"})
    before = (tmp_path / "d.npz").read_bytes()

    def boom(f, **arrays):
        f.write(b"PK partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(demos.np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        demos.save(tmp_path / "d", episodes[:1], {"env": "toy"})
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json", "d.npz"]
    assert (tmp_path / "d.npz").read_bytes() == before
    assert demos.load(tmp_path / "d", 3).num_episodes == 3


def test_save_requires_env(tmp_path, episodes):
    _raises(r"metadata must contain 'env'", demos.save, tmp_path / "d", episodes, {})
    assert os.listdir(tmp_path) == []
