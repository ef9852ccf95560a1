"""The platform a saved training reference was made on, and whether this one is the same.

Training floats are reproducible bit for bit only where the same XLA CPU code runs: the same
CPU (model and instruction set: XLA picks kernels, vector widths and FMA contraction per CPU),
the same jax/jaxlib (and mujoco, brax for the physics), the same XLA flags. So each reference
records `fingerprint()`; a test compares bit for bit where `same_platform` holds and within a
measured tolerance elsewhere (tests/reference_streams.py, tests/reference_gridworld.py).

`TDIL_PORTABLE_REFS=1` forces the tolerance path on the machine that made the reference (the
test that runs it under another XLA CPU target sets it, tests/test_portable_refs.py).
"""

from __future__ import annotations

import os
import platform
import re
from importlib import metadata

# the CPU features that change which code XLA's CPU backend emits
ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512cd", "avx512bw",
             "avx512vl", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16", "amx_int8",
             "asimd", "sve", "sve2", "bf16", "i8mm")
PACKAGES = ("jax", "jaxlib", "flax", "optax", "numpy", "mujoco", "mujoco-mjx", "brax")


def _cpuinfo() -> tuple[str, list[str]]:
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        return platform.processor() or platform.machine(), []
    model = re.search(r"^(model name|Processor|CPU part)\s*:\s*(.+)$", text, re.M)
    flags = re.search(r"^(flags|Features)\s*:\s*(.+)$", text, re.M)
    have = set(flags.group(2).split()) if flags else set()
    return (model.group(2).strip() if model else platform.machine()), [f for f in ISA_FLAGS if f in have]


def fingerprint() -> dict:
    """CPU model and ISA flags, package versions, XLA_FLAGS: what bit-exact results depend on."""
    cpu, isa = _cpuinfo()
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"machine": platform.machine(), "cpu": cpu, "isa": isa, "versions": versions,
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def forced_portable() -> bool:
    return os.environ.get("TDIL_PORTABLE_REFS", "") not in ("", "0")


def same_platform(saved: dict | None) -> bool:
    """Whether this process runs the platform `saved` (a reference's fingerprint) was made on,
    so that its floats must match bit for bit."""
    return saved is not None and not forced_portable() and saved == fingerprint()


def mismatch(saved: dict | None) -> str:
    """What differs from the reference's platform, in a few words (for messages)."""
    if saved is None:
        return "the reference records no platform"
    if forced_portable():
        return "TDIL_PORTABLE_REFS is set"
    now = fingerprint()
    return "; ".join(f"{k}: {saved.get(k)!r} -> {now[k]!r}" for k in now if saved.get(k) != now[k]) or "none"


def reference_parser(doc: str, mutations, spread_help: str):
    """The command line both reference scripts share: rewrite (no flag), --check, --mutation
    (one deliberate change of the math, after which the check must fail), --spread."""
    import argparse

    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--check", action="store_true", help="compare with the saved reference (bit for bit on its "
                   "platform, the portable comparison elsewhere or with TDIL_PORTABLE_REFS=1) instead of "
                   "rewriting it")
    p.add_argument("--mutation", default=None, choices=tuple(mutations), help="with --check: apply one "
                   "deliberate change of the math first; the check must then fail")
    p.add_argument("--spread", action="store_true", help=spread_help)
    return p
