"""R runs of one `Trainer` batched over a leading run axis, and that axis spread over devices.

    bt = make_batched(trainer, R)
    states = bt.prefill(bt.init(run_keys(cfg.seed, R)))     # every leaf [R, ...]
    states = shard_runs(states)                              # run axis across local devices
    states, metrics = bt.train_chunk(states)                 # metrics [R]

Run i of `run_keys(seed, R)` starts exactly as the single run with `--seed seed+i`.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.config import ConfigError
from tdil_jax.agent.trainer import iterations_done


class BatchedTrainer(NamedTuple):
    trainer: Any
    num_runs: int
    init: Callable          # keys [R] -> states (jitted)
    prefill: Callable       # states -> states (jitted, donated)
    train_chunk: Callable   # states -> (states, metrics [R]) (jitted once, donated)
    evaluate: Callable      # (states, keys [R]) -> dict of [R, episodes] arrays (jitted)


def run_keys(seed: int, num_runs: int):
    """One key per run: run i gets PRNGKey(seed + i), the key of the single run with
    `--seed seed+i`, so run i of a seeds program starts exactly as that single run."""
    return seed_keys(range(seed, seed + num_runs))


def seed_keys(seeds: Sequence[int]):
    """PRNGKey(s) for each seed s, stacked ([R, 2] raw keys)."""
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


def run_seeds(seed: int, seeds: int, num_values: int, process: int = 0) -> list[int]:
    """The seed of each of the seeds x num_values runs of one process: run i has seed
    seed + process * seeds + i % seeds, so every sweep value sees the same seeds and the
    processes of a multi-process launch train disjoint seeds."""
    return [seed + process * seeds + i % seeds for i in range(seeds * num_values)]


def make_batched(trainer, num_runs: int) -> BatchedTrainer:
    """The trainer's single-run functions vmapped over a leading run axis and jitted."""
    if not isinstance(num_runs, int) or num_runs < 1:
        raise ValueError(f"num_runs must be a positive integer, got {num_runs!r}")

    def _check(keys):
        if keys.shape[0] != num_runs:
            raise ValueError(f"expected {num_runs} keys (one per run), got {keys.shape[0]}")

    init_v = jax.jit(jax.vmap(trainer.init))
    eval_v = jax.jit(jax.vmap(trainer.evaluate))

    def init(keys):
        _check(keys)
        return init_v(keys)

    def chunk_v(states):
        # The runs step in lockstep, so run 0's iteration index is every run's; passed
        # unbatched, it keeps the trainer's per-iteration branches (TDIL's relabel) real
        # branches instead of selects that compute both sides every iteration.
        if trainer.train_chunk_from is None:
            return jax.vmap(trainer.train_chunk)(states)
        first = iterations_done(trainer.cfg, states.env_steps[0])
        return jax.vmap(trainer.train_chunk_from, in_axes=(0, None))(states, first)

    def evaluate(states, keys):
        _check(keys)
        return eval_v(states, keys)

    return BatchedTrainer(
        trainer=trainer, num_runs=num_runs, init=init,
        prefill=jax.jit(jax.vmap(trainer.prefill), donate_argnums=0),
        train_chunk=jax.jit(chunk_v, donate_argnums=0),
        evaluate=evaluate)


def shard_runs(states, devices=None):
    """Puts the run axis of every leaf across `devices` (default: all local devices)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    devices = list(jax.local_devices() if devices is None else devices)
    leaves = jax.tree_util.tree_leaves(states)
    R = leaves[0].shape[0]
    if R % len(devices):
        raise ConfigError(f"{R} runs cannot be split evenly over {len(devices)} devices; use a number "
                         f"of runs (seeds x sweep values) divisible by {len(devices)}")
    bad = [l.shape for l in leaves if l.ndim == 0 or l.shape[0] != R]
    if bad:
        raise ValueError(f"every leaf must have the run axis ({R}) first; got shapes {bad[:3]}")
    mesh = Mesh(np.array(devices), ("runs",))
    return jax.device_put(states, NamedSharding(mesh, P("runs")))


def placer(devices=None) -> Callable:
    """states -> states on their devices: the run axis sharded over `devices` (default: every
    local device, when there are several); on one device every leaf uncommitted, as `init` leaves them (a sweep commits the few leaves it
    sets), so fresh, swept and restored states run one compiled program."""
    if devices is not None or jax.local_device_count() > 1:
        return lambda states: shard_runs(states, devices)
    return lambda states: jax.tree_util.tree_map(
        lambda x: jnp.asarray(np.asarray(x)) if getattr(x, "committed", False) else x, states)
