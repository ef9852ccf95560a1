"""Shared fixtures: tiny configs and compiled trainers reused across tests (compiles are slow)."""

import os
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is first imported (Mesa's EGL on CPU)
# One persistent XLA cache for the whole run, both workers and every CLI subprocess (they inherit
# the environment): the many tests that build the same tiny program compile it once. Keys hash the
# program, options, versions and XLA_FLAGS (the AVX2 portable-reference runs compile their own),
# so a hit is the same executable a fresh compile would give.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), f"tdil_jax-tests-xla-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import pytest  # noqa: E402

from tdil_jax.config import make_config  # noqa: E402

# XLA CPU options for one-off compiles of large MJX steps that then run a few steps: about 3x
# quicker to compile, about 2x slower to run.
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}

TINY_SAC = dict(num_envs=4, updates_per_env_step=1.0, chunk_env_steps=400, eval_every=400,
                warmup_steps=128, batch_size=64, buffer_size=5000, hidden_sizes=(32, 32),
                eval_episodes=2, checkpoint_every=400)


# The same tiny sizes as command-line flags, for tests that drive the CLIs.
TINY_CLI = dict(num_envs=4, chunk_env_steps=200, eval_every=200, warmup_steps=128, episode_length=20,
                hidden_sizes="32,32", disc_hidden_sizes="32,32", batch_size=32)


def tiny_cli(**kw) -> list[str]:
    """`--set FIELD=VALUE` flags of TINY_CLI updated with `kw`."""
    return [a for k, v in {**TINY_CLI, **kw}.items() for a in ("--set", f"{k}={v}")]


def sigkill_during_a_checkpoint_write(argv: list, watch, env: dict, timeout: float = 240):
    """Starts `python argv` and SIGKILLs it the moment a temporary (unfinished) checkpoint folder
    appears in `watch` while a finished one already exists there. Returns (return code, the
    names in `watch` at the kill or None, the process's stderr)."""
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, *argv], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    seen, t0 = None, time.time()
    try:
        while p.poll() is None and time.time() - t0 < timeout:
            names = os.listdir(watch) if os.path.isdir(watch) else []
            if any(n.isdigit() for n in names) and any(not n.isdigit() for n in names):
                os.kill(p.pid, signal.SIGKILL)
                seen = names
                break
            time.sleep(0.0005)
    finally:
        if p.poll() is None:
            p.kill()
        err = p.communicate()[1]
    return p.returncode, seen, err


def tiny(env: str, **kw):
    return make_config(env, {**TINY_SAC, **kw})


@pytest.fixture(scope="session")
def tiny_cfg():
    return tiny


@pytest.fixture(scope="session")
def point_demo_path(tmp_path_factory):
    """A 3-episode demo of a scripted expert (move straight to the goal) on the point env."""
    import jax
    import jax.numpy as jnp

    from tdil_jax import demos
    from tdil_jax.envs import make_env
    from tdil_jax.agent.rollout import collect_episodes

    env = make_env("point")
    policy = lambda params, obs: jnp.clip((jnp.asarray([1.0, 1.0]) - obs) * 5.0, -1.0, 1.0)
    eps = collect_episodes(env, policy, None, [jax.random.PRNGKey(i) for i in range(3)], 20)
    npz, _ = demos.save(tmp_path_factory.mktemp("demo") / "point.npz", eps, {"env": "point"})
    return npz


TINY_TDIL = dict(TINY_SAC, episode_length=20, disc_hidden_sizes=(32, 32), chunk_env_steps=200,
                 eval_every=200, checkpoint_every=200)


def tiny_tdil(**kw):
    return make_config("point", {**TINY_TDIL, **kw})


# launch/paper.sh's programs at tiny sizes: 3 seeds from --seed 4 (seeds 4, 5, 6), the fast
# preset, 2 chunks of 40 updates after the 128-step warm-up (short chunks keep the vmapped
# runs within test_sweep.REL_TOL of single runs).
PAPER_TINY = dict(seeds=3, steps=208, fast=True)


def paper_extra(demo_path) -> list[str]:
    return ["--demo", str(demo_path), "--seed", "4", *tiny_cli(chunk_env_steps=40, eval_every=40)]


@pytest.fixture(scope="session")
def paper_alpha(point_demo_path, tmp_path_factory):
    """The paper's `alpha` table on point: its one program (tdil+bc, 3 seeds x the 4 alpha
    values in one vmapped program) run in-process through tdil_jax.paper.run, as
    launch/paper.sh would run it. Returns OUT/alpha."""
    from tdil_jax import paper
    from tdil_jax.train import main

    out = tmp_path_factory.mktemp("paper")
    assert paper.run(["alpha"], ["point"], out_root=out, train=main, log=lambda *a: None,
                     extra=paper_extra(point_demo_path), **PAPER_TINY) == 0
    return out / "alpha"


@pytest.fixture(scope="session")
def point_demo(point_demo_path):
    """The tiny point demo, loaded (one episode)."""
    from tdil_jax import demos

    return demos.load(point_demo_path, 1, obs_size=2, action_size=2)


@pytest.fixture(scope="session")
def tiny_tdil_trainer(point_demo):
    """One-step TDIL at the tiny sizes, compiled once for every module that uses it."""
    from tdil_jax.agent.tdil import make_tdil_trainer

    return make_tdil_trainer(tiny_tdil(), point_demo)
