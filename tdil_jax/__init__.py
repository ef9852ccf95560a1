"""tdil_jax: TDIL (ICML 2024) imitation learning from one demonstration, on MJX, in one XLA program.

Layers, bottom to top (docs/USAGE.md "Layout"): io (files, logs, plots), envs, config, demos,
agent (the algorithm and its networks), baselines, experts, run (the run machinery), then the
command lines train / evaluate / expert / expert_ars / report / paper and the grid world."""

from tdil_jax import _moved
from tdil_jax._quiet import import_mjx_quietly as _import_mjx_quietly

_moved.install()
_import_mjx_quietly()
