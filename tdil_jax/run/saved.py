"""What a run directory keeps across chunks, for one run or R runs of one program (RunDir
opens them; nothing else writes these folders):

  checkpoints/<step>  full train state (orbax; last `keep_checkpoints`), buffer included
                      unless `checkpoint_buffer` is off; R runs: run{id}/checkpoints/<step>,
                      each a single-run state; pruned only once every run has saved
  policies/<step>     actor parameters at each evaluation (R runs: stacked, [R, ...])
  best_oracle/, best_blind/, best_last/   the policy (and what scored it) with the best
                      ground-truth return, with the best relative reward (blind selection,
                      docs/DESIGN.md §8), and of the last evaluation; R runs: one checkpoint with each
                      run's own selected model stacked, and `env_steps` [R] saying when each
                      was selected (-1: not yet)
  selection.json      the running best values (R runs: a list, one entry per run)
  selection_at.json   the same as of each full-state checkpoint, so a resume goes on from
                      the selection of the checkpoint it starts from: evaluations past it
                      (a killed process's lost timeline) are forgotten, and their policies/
                      and best_*/ checkpoints deleted
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.io import write_json
from tdil_jax.io.checkpoint import CheckpointMismatch, Checkpointer
from tdil_jax.run.results import KINDS, update_selection
from tdil_jax.run.runs import Runs, saved_state


class RunDirError(ValueError):
    """The run directory cannot be used as asked."""


class Checkpoints:
    """The runs' full-state checkpoints: checkpoints/ for one run, run{id}/checkpoints/ for R."""

    def __init__(self, out: Path, runs: Runs, resume: bool, written_with=lambda: ""):
        """`written_with`: () -> what the run recorded of the package versions (for a mismatch)."""
        self.written_with = written_with
        used = [out / "checkpoints", out / "policies", *out.glob("run*/checkpoints")]
        if not resume and any(d.is_dir() and any(d.iterdir()) for d in used):
            raise RunDirError(f"run directory {str(out)!r} already holds checkpoints; resume it "
                              f"(--resume {out}) or choose another --out")
        self.runs, self.out = runs, out
        dirs = [out / "checkpoints"] if not runs.stacked else [out / f"run{i}" / "checkpoints" for i in runs.ids]
        self.ckpts = [Checkpointer(d, keep=None) for d in dirs]   # pruned by `save`

    def common_step(self) -> Optional[int]:
        """The newest step every run's checkpoints hold (None if none)."""
        common = set.intersection(*(set(c.all_steps()) for c in self.ckpts))
        return max(common) if common else None

    def resume_step(self) -> Optional[int]:
        step = self.common_step()
        if step is None and any(c.latest_step() is not None for c in self.ckpts):
            raise RunDirError(f"--resume {str(self.out)!r}: the runs' checkpoints share no step; the sweep "
                              f"cannot be resumed")
        return step

    def restore(self, step: int):
        """The runs' train states at `step`; a checkpoint another build wrote is a RunDirError that
        names the package versions that changed."""
        try:
            return self.runs.restore(self.ckpts, step)
        except CheckpointMismatch as e:
            raise RunDirError(f"--resume {str(self.out)!r}: {e}; {self.written_with()}. Resume it with "
                              f"those versions installed, or start a new run") from None

    def save(self, steps: int, state) -> None:
        saved = saved_state(self.runs.trainer.cfg, state)
        for i, ck in enumerate(self.ckpts):
            ck.save(steps, self.runs.take(saved, i))
        for ck in self.ckpts:  # only now: a kill mid-way leaves every run with the previous step
            ck.prune(self.runs.trainer.cfg.keep_checkpoints)

    def oldest_kept(self, steps: int) -> Optional[int]:
        """The oldest step every run still holds once the checkpoint at `steps` is saved and pruned."""
        have = sorted(set.intersection(*(set(c.all_steps()) for c in self.ckpts)) | {steps})
        return have[-min(self.runs.trainer.cfg.keep_checkpoints, len(have))]

    def intact(self) -> str:
        """Where a resume would start from, for an error message."""
        good = self.common_step()
        if good is None:
            return "no checkpoint had been written yet"
        if not self.runs.stacked:
            return f"the last good checkpoint (env step {good}) under {self.ckpts[0].directory} is intact"
        return f"the last good checkpoints (env step {good}) under {self.out.absolute()}/run*/ are intact"

    def close(self):
        for c in self.ckpts:
            c.close()


class Selection:
    """What each evaluation keeps: the policies (policies/), the runs' selected models (best_*/)
    and their running best values (selection.json)."""

    def __init__(self, out: Path, runs: Runs, state, resumed_at: Optional[int] = None):
        """`resumed_at`: the checkpoint step a resume starts from (None: a new run)."""
        self.runs, self.path, self.at_path = runs, out / "selection.json", out / "selection_at.json"
        self.policies = Checkpointer(out / "policies", keep=None)
        self.best = {k: Checkpointer(out / f"best_{k}", keep=None) for k in KINDS}  # pruned by `checkpointed`
        self.at = json.loads(self.at_path.read_text()) if resumed_at is not None and self.at_path.exists() else {}
        if resumed_at is None:
            saved = None
        elif str(resumed_at) in self.at:
            saved = self.at[str(resumed_at)]
            for c in (self.policies, *self.best.values()):
                c.drop_after(resumed_at)
            self.at = {k: v for k, v in self.at.items() if int(k) <= resumed_at}
            write_json(self.path, saved)
        else:  # a run directory from before selection_at.json: its selection as it was left
            saved = json.loads(self.path.read_text()) if self.path.exists() else None
        if saved is None:
            self.values = [{} for _ in range(len(runs))]
        else:
            self.values = saved if runs.stacked else [saved]
        self.kept = _restore_kept(self.best, runs.trainer.selected, state) if runs.stacked else {}

    def checkpointed(self, steps: int, keep_from: Optional[int]) -> None:
        """Remembers the selection as of the full-state checkpoint at `steps`, before that
        checkpoint is written; `keep_from`: the oldest checkpoint step still kept, so the best
        models a resume from any kept checkpoint needs stay and older ones go."""
        self.at = {k: v for k, v in self.at.items() if keep_from is None or int(k) >= keep_from}
        self.at[str(steps)] = json.loads(json.dumps(self.saved))  # a copy: `record` updates the values in place
        write_json(self.at_path, self.at)
        if keep_from is not None:
            for c in self.best.values():
                older = [s for s in c.all_steps() if s <= keep_from]
                if older:
                    c.keep_from(max(older))

    @property
    def saved(self):
        """selection.json's content: one run's dict, or R runs' list."""
        return self.values if self.runs.stacked else self.values[0]

    def record(self, rows: list[dict], state) -> None:
        """Saves this evaluation's policies (`rows`: one per run) and keeps each run's best-oracle
        (ground-truth return), best-blind (relative reward) and last models; for R runs each
        kind's checkpoint holds every run's own selected model, stacked, with `env_steps` [R]
        (when each was selected, -1 if not yet)."""
        steps, selected = rows[0]["env_steps"], self.runs.trainer.selected
        self.policies.save(steps, state.sac.actor_params)
        kinds = [update_selection(sel, row) for sel, row in zip(self.values, rows)]
        if not self.runs.stacked:
            for kind in kinds[0]:
                self.best[kind].save(steps, selected(state))
        else:
            params = None
            for kind in KINDS:
                mask = np.array([kind in k for k in kinds])
                if not mask.any():
                    continue
                params = jax.device_get(selected(state)) if params is None else params
                new = {**params, "env_steps": np.full(len(mask), steps, np.int32)}
                old = self.kept.get(kind, {**params, "env_steps": np.full(len(mask), -1, np.int32)})
                self.kept[kind] = jax.tree_util.tree_map(
                    lambda a, b: np.where(mask.reshape((-1,) + (1,) * (np.ndim(a) - 1)), a, b), new, old)
                self.best[kind].save(steps, self.kept[kind])
        write_json(self.path, self.saved)

    def close(self):
        for c in (self.policies, *self.best.values()):
            c.close()


def _restore_kept(best: dict, selected, state) -> dict:
    """The stacked selected models saved so far (a resumed sweep), on the host."""
    like = {**jax.eval_shape(selected, state),
            "env_steps": jax.ShapeDtypeStruct(state.env_steps.shape, jnp.int32)}
    return {k: jax.device_get(m.restore(None, like)) for k, m in best.items() if m.latest_step() is not None}
