"""The dependency ranges say what the suite ran on: each core dependency is bounded above, the
suite runs inside every range it claims, and the tested versions in docs/USAGE.md lie inside them."""

import re
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


def _requirements(group: str | None = None) -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = project["dependencies"] if group is None else project["optional-dependencies"][group]
    return [Requirement(r) for r in reqs]


def test_every_dependency_has_a_tested_range():
    for group in (None, "test", "adroit", "cuda"):
        for r in _requirements(group):
            ops = {s.operator for s in r.specifier}
            assert ">=" in ops and "<" in ops, f"{r}: give a lower (tested) and an upper (next breaking) bound"


def test_the_suite_runs_inside_the_ranges_it_claims():
    for r in _requirements() + _requirements("test"):
        installed = Version(metadata.version(r.name))
        assert r.specifier.contains(installed, prereleases=True), \
            f"{r.name} {installed} is outside pyproject's {r.specifier}: test it, then widen the range"


def test_readme_tested_versions_lie_inside_the_ranges():
    text = (ROOT / "docs" / "USAGE.md").read_text()   # the README's table, moved there
    section = text.split("### Tested versions", 1)[1].split("\n#", 1)[0]
    rows = dict(re.findall(r"^\| `([\w.-]+)` \| ([0-9][^|]*?) \|", section, re.M))
    reqs = {r.name: r for r in _requirements() + _requirements("test")}
    for name in ("jax", "jaxlib", "flax", "optax", "chex", "orbax-checkpoint", "mujoco", "mujoco-mjx", "brax",
                 "numpy"):
        assert name in rows, f"docs/USAGE.md's tested versions lack {name}"
        if name in reqs:
            for v in re.findall(r"\d+(?:\.\d+)+", rows[name]):
                assert reqs[name].specifier.contains(Version(v)), f"docs/USAGE.md: {name} {v} is outside {reqs[name].specifier}"
