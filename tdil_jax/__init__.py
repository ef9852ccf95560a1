"""tdil_jax: TDIL (ICML 2024) imitation learning from one demonstration, on MJX, in one XLA program."""

from tdil_jax._quiet import import_mjx_quietly as _import_mjx_quietly

_import_mjx_quietly()
