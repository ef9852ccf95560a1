"""Restructures keep single-run streams: TDIL (tdil+bc) and the SAC expert trainer on `point`,
against the reference saved from the code before them (tests/reference_streams.py): bit for
bit on the reference's platform, within a measured bound on any other."""

import json

import numpy as np

from tdil_jax import demos

import reference_streams as ref


def test_single_run_streams_match_the_reference(tmp_path):
    """Bit for bit on the platform the reference was made on; elsewhere (another CPU, jaxlib or
    XLA flags) within the portable bound of `reference_streams.compare`, whose docstring says
    why it still catches a change of the math (tests/test_portable_refs.py runs this path)."""
    import platform_ref

    info = json.loads(ref.REF_JSON.read_text())
    run = ref.run_streams(ref.configs(info["configs"]), tmp_path)
    exact = platform_ref.same_platform(info.get("platform"))
    how = "bit for bit" if exact else f"within the portable bound ({platform_ref.mismatch(info.get('platform'))})"
    bad = ref.compare_run(run, exact)
    assert not bad, f"{len(bad)} differences from the reference, {how}:\n" + "\n".join(bad[:10])
    if exact:  # the portable comparison holds wherever the bits do (tests/test_portable_refs.py runs it alone)
        assert not ref.compare_run(run, exact=False)


def test_demo_files_match_the_reference(tmp_path):
    """Saving the reference demo's episodes again writes the same metadata JSON and arrays."""
    demo = demos.load(ref.DEMO, 2)
    npz, js = demos.save(tmp_path / "d.npz", [demo.episode(i) for i in range(2)], {"env": "point"})
    assert js.read_text() == ref.DEMO.with_suffix(".json").read_text()
    with np.load(npz) as got, np.load(ref.DEMO) as want:
        assert sorted(got.files) == sorted(want.files)
        for k in want.files:
            assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
