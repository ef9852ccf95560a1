"""Every method of a grid-world config for several seeds in one vmapped program
(`train_methods`), and the selection of one run from its results."""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.gridworld.config import stacked_hparams
from tdil_jax.gridworld.state import GridTrainer, GridTrainState


class RunResult(NamedTuple):
    """Results of `train_methods`: leading axes [methods, seeds] on every array."""

    methods: tuple[str, ...]
    state: GridTrainState
    metrics: dict            # name -> [M, S, iterations, ...]
    wall_s: float            # training wall time (compile included)


def run_keys(seed: int, n: int) -> jax.Array:
    """n typed PRNG keys of the 'rbg' implementation (cheap to compile on CPU, unlike the
    default threefry, whose unrolled hash dominates the compile time of small programs)."""
    return jax.random.split(jax.random.key(seed, impl="rbg"), n)


def train_methods(trainer: GridTrainer, log: Callable[[str], None] | None = None) -> RunResult:
    """Trains every method of the config for `seeds` seeds, all in one vmapped program.

    Seeds are shared across methods (seed s of every method starts from the same networks
    and the same key stream)."""
    cfg = trainer.agent_cfg
    M, S = len(cfg.methods), cfg.seeds
    t0 = time.perf_counter()
    hparams = stacked_hparams(cfg)                                     # leaves [M, S]

    def start(keys):
        # init once per seed (every method of a seed starts from the same networks), then
        # give each method its own copy and weights, and prefill the buffers
        state = jax.vmap(trainer.init)(keys, jax.tree_util.tree_map(lambda x: x[0], hparams))
        state = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x[None], (M, *x.shape)), state)
        return jax.vmap(jax.vmap(trainer.prefill))(state.replace(hparams=hparams))

    state = jax.jit(start)(run_keys(cfg.seed, S))
    chunk = jax.jit(jax.vmap(jax.vmap(trainer.train_chunk)), donate_argnums=0)
    chunks = []
    for c in range(cfg.iterations // cfg.chunk_iterations):
        state, m = chunk(state)
        chunks.append(m)
        if log is not None:
            steps = np.asarray(m["steps_to_goal"])[..., -1].mean(axis=1)
            log(f"chunk {c + 1}/{cfg.iterations // cfg.chunk_iterations}  "
                f"{time.perf_counter() - t0:5.1f}s  steps to goal: "
                + "  ".join(f"{n}={s:.0f}" for n, s in zip(cfg.methods, steps)))
    metrics = {k: np.concatenate([np.asarray(m[k]) for m in chunks], axis=2) for k in chunks[0]}  # [M, S, T, ...]
    jax.block_until_ready(state)
    return RunResult(methods=cfg.methods, state=state, metrics=metrics,
                     wall_s=time.perf_counter() - t0)


def select(result: RunResult, method: str, seed: int = 0) -> GridTrainState:
    """The train state of one (method, seed) of a `RunResult`."""
    m = result.methods.index(method)
    return jax.tree_util.tree_map(lambda x: x[m, seed], result.state)
