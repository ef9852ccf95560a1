"""No import noise from MuJoCo's optional Warp backend; real Warp errors still show."""

import subprocess
import sys

from tdil_jax._quiet import is_missing_optional_backend


def test_only_the_missing_backend_notice_is_dropped():
    assert is_missing_optional_backend("Failed to import warp: No module named 'warp'")
    assert is_missing_optional_backend("Failed to import mujoco_warp: No module named 'warp'")
    assert not is_missing_optional_backend("Failed to import warp: CUDA driver version is insufficient")
    assert not is_missing_optional_backend("Failed to import mujoco_warp: cannot import name 'x' from 'y'")
    assert not is_missing_optional_backend("something else")


def test_importing_the_package_prints_nothing():
    p = subprocess.run([sys.executable, "-c", "import tdil_jax.envs, tdil_jax.train"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Failed to import" not in p.stdout + p.stderr
    assert p.stdout == ""
