"""Behavioural cloning: the actor regresses the demo's actions (SAC's BC loss, weight 1).

It runs inside the shared trainer so it is evaluated, logged and checkpointed exactly like
the other learners. The environments are still stepped, so its x-axis counts the same
env steps as theirs, but BC never learns from those transitions: every update samples the
demo only, and no critic is trained.
"""

from __future__ import annotations

import jax.numpy as jnp

from tdil_jax.config import algorithms
from tdil_jax.agent.trainer import Trainer, UpdateCarry, build_trainer, make_base
from tdil_jax.envs.types import expert_data, sample_expert


def make_bc_trainer(cfg, demo, env=None) -> Trainer:
    env, benv, sac = make_base(cfg, env)
    expert0 = expert_data(demo)
    B = cfg.batch_size

    def update(c: UpdateCarry, k):
        batch = sample_expert(c.extra, k, B)   # extra: the demo (ExpertData)
        sac_state, m = sac.bc_step(c.sac, batch.obs, batch.action, jnp.float32(1.0))
        return c._replace(sac=sac_state), m

    return build_trainer(cfg, env, benv, sac, update, "bc", init_extra=lambda k: expert0)


algorithms.register(algorithms.Algorithm("bc", make_bc_trainer, learner="bc", plot_keys=("bc_mse",)))
