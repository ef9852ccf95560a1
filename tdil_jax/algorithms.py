"""One entry point for every imitation learner: `make_trainer(cfg, demo, env)` by `cfg.algo`."""

from __future__ import annotations

from tdil_jax.trainer import Trainer


def make_trainer(cfg, demo, env=None) -> Trainer:
    """The trainer of `cfg.algo` (tdil and its variants, or a baseline) for a loaded demo."""
    if cfg.algo == "tdil":
        from tdil_jax.tdil import make_tdil_trainer as make
    elif cfg.algo == "bc":
        from tdil_jax.baselines.bc import make_bc_trainer as make
    elif cfg.algo == "gail":
        from tdil_jax.baselines.gail import make_gail_trainer as make
    elif cfg.algo == "pwil":
        from tdil_jax.baselines.pwil import make_pwil_trainer as make
    else:  # Config validation makes this unreachable
        raise ValueError(f"unknown algo {cfg.algo!r}")
    return make(cfg, demo, env)
