"""Silence MuJoCo's optional Warp backend when it is simply not installed.

`mujoco.mjx` tries to import `warp` / `mujoco_warp` at import time and *prints* (to stdout)
"Failed to import warp: No module named 'warp'" when the optional package is absent. We
import it once with stdout captured and drop exactly those lines; any other output (a Warp
that is installed but broken, say) is passed through unchanged.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys

_MISSING = re.compile(r"^Failed to import (warp|mujoco_warp): No module named '(warp|mujoco_warp)[\w.]*'$")


def is_missing_optional_backend(line: str) -> bool:
    """True for MuJoCo's notice that the optional Warp backend is not installed."""
    return bool(_MISSING.match(line.strip()))


def import_mjx_quietly() -> None:
    if "mujoco.mjx.warp" in sys.modules:  # imported before us: nothing left to silence
        return
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx.warp  # noqa: F401
    except ImportError:  # no mujoco at all: the real import reports it where it is needed
        pass
    finally:
        kept = [ln for ln in buf.getvalue().splitlines() if not is_missing_optional_backend(ln)]
        if kept:
            print("\n".join(kept))
