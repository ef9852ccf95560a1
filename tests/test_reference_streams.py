"""Restructures keep single-run streams bit for bit: TDIL (tdil+bc) and the SAC expert trainer
on `point`, against the reference saved from the code before them (tests/reference_streams.py)."""

import json

import numpy as np

from tdil_jax import demos

import reference_streams as ref


def _without_added(files):
    """The run files as JSON, less the fields added on purpose since the reference was taken
    (issue 19: `preset` records the named config a run used)."""
    out = {}
    for name, fs in files.items():
        out[name] = {}
        for f, text in fs.items():
            d = json.loads(text)
            if isinstance(d.get("config"), dict):
                d["config"].pop("preset", None)
            d.pop("preset", None)
            out[name][f] = d
    return out


def test_single_run_streams_match_the_reference(tmp_path):
    saved, info = np.load(ref.REF_NPZ), json.loads(ref.REF_JSON.read_text())
    streams, files = ref.run_streams(ref.configs(info["configs"]), tmp_path)
    assert _without_added(files) == _without_added(info["files"])  # config.json and selection.json
    got = {f"{name}|{k}": v for name, a in streams.items() for k, v in a.items()}
    assert sorted(got) == sorted(saved.files)
    differ = [k for k in saved.files if got[k].dtype != saved[k].dtype or got[k].shape != saved[k].shape
              or not np.array_equal(got[k], saved[k], equal_nan=True)]
    assert not differ, f"{len(differ)} of {len(saved.files)} arrays differ from the reference, e.g. {differ[:5]}"


def test_demo_files_match_the_reference(tmp_path):
    """Saving the reference demo's episodes again writes the same metadata JSON and arrays."""
    demo = demos.load(ref.DEMO, 2)
    npz, js = demos.save(tmp_path / "d.npz", [demo.episode(i) for i in range(2)], {"env": "point"})
    assert js.read_text() == ref.DEMO.with_suffix(".json").read_text()
    with np.load(npz) as got, np.load(ref.DEMO) as want:
        assert sorted(got.files) == sorted(want.files)
        for k in want.files:
            assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
