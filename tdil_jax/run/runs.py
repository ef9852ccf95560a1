"""The runs one program trains, as the host loop drives them: one run of a `Trainer`, or R
runs of it batched over a leading run axis (`batching.make_batched`). `Runs` is the one
interface `loop.run` sees: fresh and restored states, the chunk, each run's evaluation and
each run's slice of a tree."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.agent import buffer as buffer_lib


def eval_key(seed: int, env_steps: int):
    """Evaluation keys depend only on the seed and the step, not on the training stream."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0x5EED), env_steps)


def run_slice(tree, i: int):
    """Run i of a tree whose leaves all have the run axis first."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def saved_state(cfg, state):
    """What a full-state checkpoint holds: the state, less the buffer unless `checkpoint_buffer`."""
    return state if cfg.checkpoint_buffer else state.replace(buffer=None)


def _identity(states):
    return states


@dataclasses.dataclass(frozen=True)
class Runs:
    """R runs of one trainer stepped in lockstep. `stacked`: every leaf of their states has the
    run axis first (R batched runs); otherwise the states are one run's own (`one_run`)."""
    trainer: Any                      # the single-run Trainer: cfg, init, selected
    seeds: Sequence[int]              # run i's seed: its eval keys are eval_key(seed, step)
    ids: Sequence[Optional[int]]      # run i's id: `seed` of its metric rows, its folder run{id}/;
                                      # None for one run (rows without an id, the single-run layout)
    columns: Sequence[dict]           # extra columns of run i's rows (its sweep value)
    init: Callable[[], Any]           # () -> fresh states: keyed, sweep values set, placed
    prefill: Callable                 # states -> states after the warm-up (jitted, donated)
    train_chunk: Callable             # states -> (states, metrics) (jitted once, donated)
    evaluate: Callable                # (states, keys) -> evaluator outputs (stacked: [R, ...])
    place: Callable = _identity       # states -> states on their devices (fresh and restored alike, so
                                      # that a resume in the same process reuses the compiled chunk)
    stacked: bool = True

    def __len__(self) -> int:
        return len(self.seeds)

    def take(self, tree, i: int):
        """Run i's part of a tree of these runs."""
        return run_slice(tree, i) if self.stacked else tree

    def stack(self, parts: list):
        """The runs' trees (one per run, on the host) as one tree of these runs."""
        if not self.stacked:
            (tree,) = parts
            return tree
        return jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])), *parts)

    def evaluations(self, states, env_steps: int) -> list[dict]:
        """Each run's evaluation outputs on the host, with the keys of its own seed."""
        keys = [eval_key(s, env_steps) for s in self.seeds]
        if not self.stacked:
            return [jax.device_get(self.evaluate(states, keys[0]))]
        ev = jax.device_get(self.evaluate(states, jnp.stack(keys)))
        return [{k: v[i] for k, v in ev.items()} for i in range(len(self))]

    def restore(self, ckpts: list, step=None):
        """The runs' full train states from checkpoint `step` of each run's Checkpointer (latest
        if None); without a checkpointed buffer, an empty one refilled by a warm-up from the
        restored policy (not an exact resume)."""
        cfg = self.trainer.cfg
        abstract = jax.eval_shape(self.trainer.init, jax.random.PRNGKey(cfg.seed))
        state = self.stack([c.restore(step, saved_state(cfg, abstract)) for c in ckpts])
        if not cfg.checkpoint_buffer:
            empty = buffer_lib.init(cfg.buffer_size, abstract.buffer.data.obs.shape[-1],
                                    abstract.buffer.data.action.shape[-1], cfg.num_envs)
            steps = jax.device_get(state.env_steps)  # a host copy: prefill donates the state
            state = self.prefill(state.replace(buffer=self.stack([empty] * len(ckpts))))\
                .replace(env_steps=jnp.asarray(steps))
        return self.place(state)


def one_run(trainer) -> Runs:
    """The single run of `trainer`, keyed by `cfg.seed`."""
    seed = trainer.cfg.seed
    return Runs(trainer, seeds=(seed,), ids=(None,), columns=({},),
                init=lambda: trainer.init(jax.random.PRNGKey(seed)), prefill=trainer.prefill,
                train_chunk=trainer.train_chunk, evaluate=trainer.evaluate, stacked=False)
