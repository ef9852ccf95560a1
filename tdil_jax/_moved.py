"""The modules' paths before the package was split into layers: `import tdil_jax.sac` (and
`from tdil_jax import sac`) still give `tdil_jax.agent.sac`, the same module object."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

MOVED = {
    "checkpoint": "io.checkpoint", "logger": "io.logger", "plots": "io.plots", "video": "io.video",
    "types": "envs.types", "protocols": "envs.protocols",
    "algorithms": "config.algorithms", "validation": "config.validation", "presets": "config.presets",
    "hparams": "config.hparams",
    "networks": "agent.networks", "buffer": "agent.buffer", "sac": "agent.sac", "levers": "agent.levers",
    "discriminator": "agent.discriminator", "rewards": "agent.rewards", "rollout": "agent.rollout",
    "trainer": "agent.trainer", "tdil": "agent.tdil",
    "ars": "experts.ars",
    "batching": "run.batching", "sweep_spec": "run.sweep_spec", "cpu_note": "run.cpu_note",
    "metrics": "run.metrics", "results": "run.results", "runs": "run.runs", "rundir": "run.rundir",
    "loop": "run.loop", "sweep": "run.sweep", "cli": "run.cli",
}


class _OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds `tdil_jax.<old>` and loads it as the module now at `tdil_jax.<new>`."""

    def find_spec(self, name, path=None, target=None):
        head, _, old = name.partition(".")
        if head == "tdil_jax" and old in MOVED:
            return importlib.util.spec_from_loader(name, self)
        return None

    def create_module(self, spec):
        return importlib.import_module("tdil_jax." + MOVED[spec.name.partition(".")[2]])

    def exec_module(self, module):
        pass  # already executed under its new name


def install() -> None:
    if not any(isinstance(f, _OldPaths) for f in sys.meta_path):
        sys.meta_path.append(_OldPaths())
