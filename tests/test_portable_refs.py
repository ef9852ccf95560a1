"""The portable path of the training references, run on the development machine too: the
streams reference rechecked in a fresh process under another XLA CPU target
(--xla_cpu_max_isa=AVX2) with the platform match switched off (TDIL_PORTABLE_REFS=1), so
the comparison a user on another CPU gets is the one that runs, and it passes. (On the
development CPU no XLA option we tried moves a bit of these programs, so the forced mismatch
is what makes the portable path run; the bound's basis is a real reordering, measured with
`python tests/reference_streams.py --spread`.) The grid world's portable path runs in-process
on its trained fixture (tests/test_gridworld.py)."""

import os
import subprocess
import sys
from pathlib import Path

import platform_ref

HERE = Path(__file__).parent


def test_streams_pass_the_portable_comparison_under_another_cpu_target():
    flags = os.environ.get("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    env = {**os.environ, "TDIL_PORTABLE_REFS": "1", "XLA_FLAGS": f"{flags} --xla_cpu_max_isa=AVX2",
           "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([sys.executable, str(HERE / "reference_streams.py"), "--check"], env=env,
                       capture_output=True, text=True, timeout=600)
    last = [ln for ln in p.stderr.splitlines() if "problems" in ln or ln.startswith("  ")]
    assert p.returncode == 0, p.stderr[-3000:]
    assert "portable bound (TDIL_PORTABLE_REFS is set)" in "\n".join(last) and "0 problems" in "\n".join(last)


def test_platform_match_is_what_the_references_recorded(monkeypatch):
    saved = platform_ref.fingerprint()
    assert platform_ref.same_platform(saved)
    assert not platform_ref.same_platform({**saved, "cpu": "another CPU"})
    assert "cpu" in platform_ref.mismatch({**saved, "cpu": "another CPU"})
    monkeypatch.setenv("TDIL_PORTABLE_REFS", "1")
    assert not platform_ref.same_platform(saved)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX2")
    monkeypatch.delenv("TDIL_PORTABLE_REFS")
    assert not platform_ref.same_platform(saved), "another XLA target is another platform"
