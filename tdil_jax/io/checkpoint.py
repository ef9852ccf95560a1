"""Orbax checkpoints of the whole train state and of policies."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Optional

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp


class CheckpointMismatch(ValueError):
    """A checkpoint whose leaves do not fit the structure asked for (another build wrote it)."""


def _leaf_key(i: int) -> str:
    return f"leaf{i:05d}"


def _payload(tree: Any) -> dict:
    """The tree's non-empty leaves keyed by position (orbax refuses zero-size arrays, which
    MJX data holds, e.g. `act` for models without actuator state)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {_leaf_key(i): l for i, l in enumerate(leaves) if math.prod(l.shape) > 0}


class Checkpointer:
    """Keeps the last `keep` checkpoints of a pytree under `directory`, one per step.

    Orbax writes each checkpoint into a temporary folder and renames it when complete,
    so a kill during a write leaves the previous checkpoints loadable.
    """

    def __init__(self, directory: str | Path, keep: Optional[int] = 3):
        self.directory = Path(directory).absolute()
        self._mngr = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                                 enable_async_checkpointing=False))

    def save(self, step: int, tree: Any) -> None:
        self._mngr.save(int(step), args=ocp.args.StandardSave(_payload(tree)))
        self._mngr.wait_until_finished()

    def latest_step(self) -> Optional[int]:
        return self._mngr.latest_step()

    def all_steps(self) -> list[int]:
        return list(self._mngr.all_steps())

    def prune(self, keep: Optional[int]) -> None:
        """Deletes all but the newest `keep` checkpoints (None: keeps all)."""
        if keep is not None:
            for step in sorted(self.all_steps())[:-keep]:
                self._mngr.delete(step)

    def drop_after(self, step: int) -> None:
        """Deletes the checkpoints past `step` (a resumed run's lost timeline)."""
        for s in self.all_steps():
            if s > step:
                self._mngr.delete(s)

    def keep_from(self, step: int) -> None:
        """Deletes the checkpoints before `step`."""
        for s in self.all_steps():
            if s < step:
                self._mngr.delete(s)

    def restore(self, step: Optional[int], like: Any) -> Any:
        """Restores `step` (latest if None) into the structure, shapes and dtypes of `like`."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint under {self.directory}")
        leaves, treedef = jax.tree_util.tree_flatten(like)
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, _payload(like))
        try:
            got = self._mngr.restore(int(step), args=ocp.args.StandardRestore(abstract))
        except (ValueError, KeyError) as e:  # orbax: "Structure mismatch", or a leaf's shape / dtype
            why = "other leaves" if "Structure mismatch" in str(e) else str(e).splitlines()[0][:120]
            raise CheckpointMismatch(f"checkpoint {step} under {self.directory} does not fit the train "
                                     f"state of this build ({why})") from e
        out = [got[_leaf_key(i)] if _leaf_key(i) in got else jnp.zeros(l.shape, l.dtype)
               for i, l in enumerate(leaves)]
        return jax.tree_util.tree_unflatten(treedef, out)

    def close(self):
        self._mngr.close()
