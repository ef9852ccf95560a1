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


def test_no_cli_prints_brax_maintenance_notice(tmp_path):
    """Each CLI that builds a MuJoCo env (here: hopper, refused after the env is built, for an
    --out that is a file) shows its one error line, not brax's UserWarning."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    for module in ("tdil_jax.expert", "tdil_jax.train"):
        p = subprocess.run([sys.executable, "-m", module, "--env", "hopper", "--out", str(blocker / "run")],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 2, (module, p.stderr)
        assert "Brax System" not in p.stderr and "UserWarning" not in p.stderr, (module, p.stderr)
        assert p.stderr.strip().count("\n") == 0 and p.stderr.startswith("error:"), (module, p.stderr)
