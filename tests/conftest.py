"""Shared fixtures: tiny configs and compiled trainers reused across tests (compiles are slow)."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from tdil_jax.config import make_config  # noqa: E402

TINY_SAC = dict(num_envs=4, updates_per_env_step=1.0, chunk_env_steps=400, eval_every=400,
                warmup_steps=128, batch_size=64, buffer_size=5000, hidden_sizes=(32, 32),
                eval_episodes=2, checkpoint_every=400)


def tiny(env: str, **kw):
    return make_config(env, {**TINY_SAC, **kw})


@pytest.fixture(scope="session")
def tiny_cfg():
    return tiny
