"""The short host loop between jitted chunks: evaluation, model selection, logging,
checkpoints, progress. Nothing here runs inside jit. One chunk = `cfg.chunk_env_steps`
environment steps. The same loop drives one run (a `Trainer`) and R runs of one program
(`runs.Runs`, built by `sweep.run_sweep`): the run directory is tdil_jax/run/rundir.py's
layout, with metrics.jsonl/.csv, tb/ and learning_curve.png beside it (R runs: one row per
run and chunk, `seed` = the run's id).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Optional

import jax
import numpy as np

from tdil_jax.io.logger import MetricsLogger, Progress
from tdil_jax.run.deadline import Deadline
from tdil_jax.run.metrics import BLIND_KEY, SUCCESS_KEY, eval_row
from tdil_jax.io.plots import plot_curves
from tdil_jax.run.rundir import RunDir
from tdil_jax.run.saved import Checkpoints
from tdil_jax.run.runs import Runs, one_run

EVAL_PROGRESS = (("ret", "eval/return"), ("succ", SUCCESS_KEY), ("rel", BLIND_KEY))  # on the bar after an eval


@dataclasses.dataclass
class RunResult:
    state: object           # the final train state (R runs: every leaf [R, ...])
    history: list           # one dict per evaluation (and run, with its `seed` id) of this process
    out_dir: Path
    wall_clock_s: float     # seconds of training, summed over the segments of a resumed run
    compile_s: float        # of this process's first chunk
    selection: Any          # best oracle / blind values and steps over the whole run (R runs: a list)


def run(trainer, out_dir: str | Path, *, runs: Optional[Runs] = None, resume: bool = False,
        quiet: bool = False, demo_return: Optional[float] = None,
        references: Optional[dict] = None, plot_keys=("eval/return",), progress=(), title: Optional[str] = None,
        run_info: Optional[dict] = None, deadline_s: Optional[float] = None) -> RunResult:
    """Trains to `cfg.total_env_steps`, writing metrics, checkpoints and curves under out_dir.

    One run of `trainer` by default; with `runs`, its R runs in lockstep, each with its own
    metrics rows, checkpoints and selected models (tdil_jax/run/rundir.py). Each evaluation's row
    is `metrics.eval_row` (with the relative reward used for blind selection when the trainer
    scores episodes, and the return normalised by `demo_return` when given). With
    `deadline_s`, the run stops (evaluated and checkpointed) at the last chunk boundary from
    which the next chunk, timed as the longest one after the compiling first, would end past that
    many seconds (the first chunk always runs); `resume=True` continues a run from its last checkpoint, bit for
    bit when the buffer was checkpointed. A non-finite metric or parameter (of any run)
    stops the program before that chunk is checkpointed (FloatingPointError). `progress`:
    (label, metric) pairs for the progress bar; `references` maps plotted keys to a dashed
    "demo" line."""
    runs = one_run(trainer) if runs is None else runs
    cfg, out = runs.trainer.cfg, Path(out_dir)
    t_start, deadline = time.time(), Deadline(deadline_s)  # the deadline counts this process; time_s the whole run
    out.mkdir(parents=True, exist_ok=True)
    rd = RunDir(out)
    ckpts = rd.checkpoints(runs, resume)
    start = ckpts.resume_step() if resume else None
    if start is None:
        rd.write_config(cfg.to_dict(), **(run_info or {}))
        state = jax.block_until_ready(runs.prefill(runs.init()))
    else:
        state = ckpts.restore(start)
        t_start -= rd.elapsed_at(start)  # time_s and wall_clock_s go on from the earlier segments
    selection = rd.selection(runs, state, resumed_at=start)
    steps = last_ckpt = int(runs.take(state.env_steps, 0))
    chunk0, evals_every = _chunks_done(cfg, steps), cfg.eval_every // cfg.chunk_env_steps
    total = cfg.warmup_iterations * cfg.num_envs + cfg.num_chunks * cfg.chunk_env_steps
    logger, history, compile_s = MetricsLogger(out, keep_until=start), [], 0.0
    try:
        with Progress(total, quiet=quiet) as bar:
            bar.update(steps)
            for c in range(chunk0, cfg.num_chunks):
                t0 = time.time()
                deadline.start()
                state, metrics = runs.train_chunk(state)
                metrics = jax.device_get(metrics)
                steps, grad_steps = (int(runs.take(x, 0)) for x in jax.device_get((state.env_steps, state.grad_steps)))
                compile_s = time.time() - t0 if c == chunk0 else compile_s
                rows = [{"env_steps": steps, "grad_steps": grad_steps, "time_s": time.time() - t_start,
                         **{k: float(runs.take(v, i)) for k, v in metrics.items()}, **runs.columns[i]}
                        for i in range(len(runs))]
                bad = _nonfinite(rows, metrics, state, runs)
                if bad:
                    _write_rows(logger, steps, rows, runs)
                    raise FloatingPointError(_nonfinite_message(bad, c, steps, ckpts, runs))
                last = c == cfg.num_chunks - 1 or deadline.out_of_time()
                shown = progress
                if (c + 1) % evals_every == 0 or last or c == chunk0:
                    for i, (row, ev) in enumerate(zip(rows, runs.evaluations(state, steps))):
                        row.update(eval_row(ev, demo_return))
                        history.append(dict(row) if runs.ids[i] is None else {**row, "seed": runs.ids[i]})
                    selection.record(rows, state)
                    shown = (*EVAL_PROGRESS, *progress)
                _write_rows(logger, steps, rows, runs)
                if steps - last_ckpt >= cfg.checkpoint_every or last:
                    selection.checkpointed(steps, ckpts.oldest_kept(steps))
                    ckpts.save(steps, state)
                    last_ckpt = steps
                bar.update(steps, **{label: float(np.mean([r[k] for r in rows])) for label, k in shown if k in rows[0]})
                if last:
                    break
                deadline.done()
    finally:
        logger.close()
        ckpts.close()
        selection.close()
    _plot(out, runs, plot_keys, title or f"{cfg.env}", references)
    return RunResult(state=state, history=history, out_dir=out, wall_clock_s=time.time() - t_start,
                     compile_s=compile_s, selection=selection.saved)


def _write_rows(logger, steps: int, rows: list[dict], runs: Runs) -> None:
    for row, run_id in zip(rows, runs.ids):
        logger.write(steps, row, seed=run_id)


def _plot(out: Path, runs: Runs, plot_keys, title: str, references) -> None:
    """learning_curve.png from metrics.jsonl (a sweep's runs labelled and banded by their value)
    and, for a sweep of several values, learning_curve_FIELD=VALUE.png of each value's seeds."""
    rows = [r for r in RunDir(out).metrics() if "eval/return" in r]
    if not rows:
        return
    labels = {i: _setting(c) for i, c in zip(runs.ids, runs.columns) if c}
    if labels:
        rows = [{**r, "setting": labels.get(r.get("seed"), ("", ""))[0]} for r in rows]
    plot_curves(rows, out / "learning_curve.png", x="env_steps", ys=(*plot_keys, SUCCESS_KEY),
                title=title, reference=references, group="setting" if labels else None)
    settings = dict(labels.values())   # label -> file name part, in the runs' order
    for label, name in settings.items() if len(settings) > 1 else ():
        mine = [r for r in rows if r["setting"] == label]
        plot_curves(mine, out / f"learning_curve_{name}.png", x="env_steps",
                    ys=("eval/normalized_return", BLIND_KEY, SUCCESS_KEY),
                    title=f"{title}: {label}, {len({r['seed'] for r in mine})} seeds",
                    reference={"eval/normalized_return": 1.0})


def _setting(columns: dict) -> tuple[str, str]:
    """A run's sweep value columns ({'sweep/beta': 0.5} or {'sweep/w/0': 1, 'sweep/w/1': 0}) as
    (label 'beta=0.5' / 'w=1/0', file name part 'beta=0.5' / 'w=1_0')."""
    field = next(iter(columns)).split("/")[1]
    parts = [f"{v:g}" for v in columns.values()]
    return f"{field}={'/'.join(parts)}", f"{field}={'_'.join(parts)}"


def _nonfinite(rows: list[dict], metrics: dict, state, runs: Runs) -> list[tuple]:
    """(run index, names) of each run with a non-finite metric or SAC parameter."""
    bad = [(i, [k for k in metrics if k != "train/return" and not np.isfinite(row[k])])
           for i, row in enumerate(rows)]
    if not bool(params_finite(state.sac)):  # one flag per chunk, reduced on device
        for i, names in bad:
            if not runs.stacked or not bool(params_finite(runs.take(state.sac, i))):
                names.append("SAC parameters")
    return [(i, names) for i, names in bad if names]


def _nonfinite_message(bad: list[tuple], c: int, steps: int, ckpts: Checkpoints, runs: Runs) -> str:
    what = "; ".join(", ".join(names) + ("" if runs.ids[i] is None else f" in run {runs.ids[i]}")
                     for i, names in bad)
    fix = ", drop the sweep values of those runs" if runs.stacked else ""
    return (f"non-finite {what} in chunk {c} (env step {steps}); {ckpts.intact()}: lower the learning "
            f"rates{fix} or check the demo")


@jax.jit
def params_finite(tree):
    """True when every floating-point leaf of `tree` is finite (one scalar, computed on device)."""
    import jax.numpy as jnp

    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
              if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def _chunks_done(cfg, env_steps: int) -> int:
    return max(0, (env_steps - cfg.warmup_iterations * cfg.num_envs) // cfg.chunk_env_steps)
