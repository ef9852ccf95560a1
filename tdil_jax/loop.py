"""The short host loop between jitted chunks: evaluation, model selection, logging,
checkpoints, progress. Nothing here runs inside jit. One chunk = `cfg.chunk_env_steps`
environment steps. The same loop drives one run (a `Trainer`) and R runs of one program
(`Runs`: the trainer batched over a leading run axis, built by `sweep.run_sweep`).

Run directory:
  config.json         the config and a format version (written once, atomically)
  checkpoints/<step>  full train state (orbax; last `keep_checkpoints`), buffer included
                      unless `checkpoint_buffer` is off; R runs: run{id}/checkpoints/<step>,
                      each a single-run state, pruned only once every run has saved
  policies/<step>     actor parameters at each evaluation (R runs: stacked, [R, ...])
  best_oracle/, best_blind/, best_last/   the policy (and discriminator) with the best
                      ground-truth return, with the best relative reward (blind selection,
                      docs/DESIGN.md §8), and of the last evaluation; R runs: one checkpoint with each
                      run's own selected model stacked, and `env_steps` [R] saying when each
                      was selected (-1: not yet)
  selection.json      the running best values (R runs: a list, one entry per run), so a
                      resumed run keeps selecting correctly
  metrics.jsonl/.csv, tb/, learning_curve.png   (R runs: one row per run and chunk, `seed` =
                      the run's id)
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax import buffer as buffer_lib
from tdil_jax.checkpoint import Checkpointer
from tdil_jax.io import write_json
from tdil_jax.logger import MetricsLogger, Progress, read_jsonl
from tdil_jax.metrics import BLIND_KEY, SUCCESS_KEY, eval_row
from tdil_jax.plots import plot_curves
from tdil_jax.protocols import metric_names as protocol_names
from tdil_jax.tdil import TDILState

FORMAT_VERSION = 1
KINDS = ("oracle", "blind", "last")  # the selected models


class RunDirError(ValueError):
    """The run directory cannot be used as asked."""


@dataclasses.dataclass
class RunResult:
    state: object           # the final train state (R runs: every leaf [R, ...])
    history: list           # one dict per evaluation (and run, with its `seed` id) of this process
    out_dir: Path
    wall_clock_s: float
    compile_s: float
    selection: Any          # best oracle / blind values and steps over the whole run (R runs: a list)


@dataclasses.dataclass(frozen=True)
class Runs:
    """R runs of one trainer in one program, batched over a leading run axis: what `run`
    needs beyond the single-run trainer. Built by `sweep.run_sweep`."""
    batched: Any                      # sweep.BatchedTrainer of the trainer (num_runs = R)
    seeds: Sequence[int]              # run i's seed: its eval keys are eval_key(seed, step)
    ids: Sequence[int]                # run i's id: `seed` of its metric rows, its folder run{id}/
    columns: Sequence[dict]           # extra columns of run i's rows (its sweep value)
    init: Callable[[], Any]           # () -> fresh states [R, ...]: keyed, sweep values set, placed
    place: Callable[[Any], Any]       # states -> states on their devices (fresh and restored alike, so
                                      # that a resume in the same process reuses the compiled chunk)


def eval_key(seed: int, env_steps: int):
    """Evaluation keys depend only on the seed and the step, not on the training stream."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0x5EED), env_steps)


def selected_params(state) -> dict:
    """What a selected model keeps: the actor and, for TDIL, the discriminator that scored it."""
    out = {"actor": state.sac.actor_params}
    if isinstance(state.extra, TDILState):
        out["disc"] = state.extra.disc_params
    return out


def run_slice(tree, i: int):
    """Run i of a tree whose leaves all have the run axis first."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _saved_state(cfg, state):
    return state if cfg.checkpoint_buffer else state.replace(buffer=None)


def restore_state(trainer, ckpt, step=None, runs: Optional[Runs] = None):
    """The full train state of checkpoint `step` (latest if None). For R runs, `ckpt` is the
    list of the runs' Checkpointers and the states are stacked along the run axis."""
    cfg = trainer.cfg
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed))
    if runs is None:
        state, prefill = ckpt.restore(step, _saved_state(cfg, abstract)), trainer.prefill
    else:
        parts = [c.restore(step, _saved_state(cfg, abstract)) for c in ckpt]  # stacked on the host
        state = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])), *parts)
        prefill = runs.batched.prefill
    if not cfg.checkpoint_buffer:
        # refill an empty buffer with a warm-up from the restored policy (not an exact resume)
        env_steps = state.env_steps
        empty = buffer_lib.init(cfg.buffer_size, abstract.buffer.data.obs.shape[-1],
                                abstract.buffer.data.action.shape[-1], cfg.num_envs)
        if runs is not None:
            empty = jax.tree_util.tree_map(lambda x: jnp.stack([x] * len(ckpt)), empty)
        state = prefill(state.replace(buffer=empty)).replace(env_steps=env_steps)
    return state if runs is None else runs.place(state)


def _common_step(ckpts: list) -> Optional[int]:
    """The newest step every run's checkpoints hold (None if none)."""
    common = set.intersection(*(set(c.all_steps()) for c in ckpts))
    return max(common) if common else None


def run(trainer, out_dir: str | Path, *, runs: Optional[Runs] = None, resume: bool = False,
        quiet: bool = False, demo_return: Optional[float] = None,
        references: Optional[dict] = None, plot_keys=("eval/return",), title: Optional[str] = None,
        run_info: Optional[dict] = None, deadline_s: Optional[float] = None) -> RunResult:
    """Trains to `cfg.total_env_steps`, writing metrics, checkpoints and curves under out_dir.

    One run by default; with `runs`, the R runs of `runs.batched` in lockstep, each with its
    own metrics rows, checkpoints and selected models (module docstring). Each evaluation's
    row is `metrics.eval_row` (with the relative reward used for blind selection when the
    trainer scores episodes, and the return normalised by `demo_return` when given). With
    `deadline_s`, the run stops (evaluated and checkpointed) after the first chunk that ends
    past that many seconds; `resume=True` continues a run from its last checkpoint, bit for
    bit when the buffer was checkpointed. A non-finite metric or parameter (of any run)
    stops the program before that chunk is checkpointed (FloatingPointError). `references`
    maps plotted keys to a dashed "demo" line."""
    cfg = trainer.cfg
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    used = [out / "checkpoints", out / "policies", *out.glob("run*/checkpoints")]
    if not resume and any(d.is_dir() and any(d.iterdir()) for d in used):
        raise RunDirError(f"run directory {str(out)!r} already holds checkpoints; resume it "
                          f"(--resume {out}) or choose another --out")
    R = 1 if runs is None else len(runs.seeds)
    take = (lambda tree, i: tree) if runs is None else run_slice
    if runs is None:
        ckpts = [Checkpointer(out / "checkpoints", keep=cfg.keep_checkpoints)]
    else:  # pruned by hand once every run has saved, so that the runs always share a step
        ckpts = [Checkpointer(out / f"run{i}" / "checkpoints", keep=None) for i in runs.ids]
    policies = Checkpointer(out / "policies", keep=None)
    best = {k: Checkpointer(out / f"best_{k}", keep=1) for k in KINDS}
    managers = (*ckpts, policies, *best.values())
    t_start = time.time()
    sel_path = out / "selection.json"
    start_step = None
    if resume:
        start_step = ckpts[0].latest_step() if runs is None else _common_step(ckpts)
        if start_step is None and any(c.latest_step() is not None for c in ckpts):
            raise RunDirError(f"--resume {str(out)!r}: the runs' checkpoints share no step; the sweep "
                              f"cannot be resumed")
    if start_step is not None:
        state = restore_state(trainer, ckpts[0] if runs is None else ckpts, start_step, runs)
        selection = json.loads(sel_path.read_text()) if sel_path.exists() else None
    else:
        write_json(out / "config.json", {"format_version": FORMAT_VERSION, "config": cfg.to_dict(),
                                         **(run_info or {})})
        if runs is None:
            state = trainer.prefill(trainer.init(jax.random.PRNGKey(cfg.seed)))
        else:
            state = runs.batched.prefill(runs.init())
        jax.block_until_ready(state)
        selection = None
    sels = ([selection or {}] if runs is None else selection or [{} for _ in range(R)])
    kept = {} if runs is None else _restore_kept(best, state)
    train_chunk = trainer.train_chunk if runs is None else runs.batched.train_chunk
    compile_s = 0.0
    steps = int(take(state.env_steps, 0))
    chunk0 = _chunks_done(cfg, steps)
    history: list[dict] = []
    logger = MetricsLogger(out)
    total = cfg.warmup_iterations * cfg.num_envs + cfg.num_chunks * cfg.chunk_env_steps
    last_ckpt = steps
    evals_every = cfg.eval_every // cfg.chunk_env_steps
    with Progress(total, quiet=quiet) as bar:
        bar.update(steps)
        for c in range(chunk0, cfg.num_chunks):
            t0 = time.time()
            state, metrics = train_chunk(state)
            metrics = jax.device_get(metrics)
            steps, grad_steps = (int(take(x, 0)) for x in jax.device_get((state.env_steps, state.grad_steps)))
            if c == chunk0:
                compile_s = time.time() - t0
            now = time.time() - t_start
            rows = [{"env_steps": steps, "grad_steps": grad_steps, "time_s": now,
                     **{k: float(take(v, i)) for k, v in metrics.items()},
                     **({} if runs is None else runs.columns[i])} for i in range(R)]
            bad = _nonfinite(rows, metrics, state, runs)
            if bad:
                _write_rows(logger, steps, rows, runs)
                logger.close()
                msg = _nonfinite_message(bad, c, steps, ckpts, runs)
                for m in managers:
                    m.close()
                raise FloatingPointError(msg)
            last = c == cfg.num_chunks - 1 or (deadline_s is not None and time.time() - t_start > deadline_s)
            postfix = {}
            if (c + 1) % evals_every == 0 or last or c == chunk0:
                evs = _evaluate_runs(trainer, state, steps, runs)
                for i, row in enumerate(rows):
                    row.update(eval_row(evs[i], demo_return))
                    history.append(dict(row) if runs is None else {**row, "seed": runs.ids[i]})
                policies.save(steps, state.sac.actor_params)
                if runs is None:
                    _select(sels[0], rows[0], state, best)
                else:
                    _select_runs(sels, rows, state, best, kept)
                write_json(sel_path, sels[0] if runs is None else sels)
                for k_short, k in (("ret", "eval/return"), ("succ", SUCCESS_KEY), ("rel", BLIND_KEY)):
                    if k in rows[0]:
                        postfix[k_short] = _mean(rows, k)
            for k_short, k in (("pos", "td/acc_pos"), ("easy", "td/acc_easy"), ("hard", "td/acc_hard")):
                if k in rows[0]:
                    postfix[k_short] = _mean(rows, k)
            _write_rows(logger, steps, rows, runs)
            if steps - last_ckpt >= cfg.checkpoint_every or last:
                _save_checkpoints(ckpts, steps, _saved_state(cfg, state), runs, cfg.keep_checkpoints)
                last_ckpt = steps
            bar.update(steps, **postfix)
            if last:
                break
    logger.close()
    wall = time.time() - t_start
    rows = [r for r in (read_jsonl(out / "metrics.jsonl") if (out / "metrics.jsonl").is_file() else [])
            if "eval/return" in r]
    if rows:
        group = None
        if runs is not None and any(runs.columns):   # a sweep: runs labelled and banded by their value
            label = {i: ", ".join(f"{k.split('/', 1)[1]}={v:g}" for k, v in c.items())
                     for i, c in zip(runs.ids, runs.columns)}
            rows, group = [{**r, "setting": label.get(r.get("seed"), "")} for r in rows], "setting"
        plot_curves(rows, out / "learning_curve.png", x="env_steps", ys=(*plot_keys, SUCCESS_KEY),
                    title=title or f"{cfg.env}", reference=references, group=group)
    for m in managers:
        m.close()
    return RunResult(state=state, history=history, out_dir=out, wall_clock_s=wall, compile_s=compile_s,
                     selection=sels[0] if runs is None else sels)


def _mean(rows: list[dict], key: str) -> float:
    return rows[0][key] if len(rows) == 1 else float(np.mean([r[key] for r in rows]))


def _write_rows(logger, steps: int, rows: list[dict], runs: Optional[Runs]) -> None:
    for i, row in enumerate(rows):
        logger.write(steps, row, seed=None if runs is None else runs.ids[i])


def _nonfinite(rows: list[dict], metrics: dict, state, runs: Optional[Runs]) -> list[tuple]:
    """(run index, names) of each run with a non-finite metric or SAC parameter."""
    bad = [(i, [k for k in metrics if k != "train/return" and not np.isfinite(row[k])])
           for i, row in enumerate(rows)]
    if not bool(_params_finite(state.sac)):  # one flag per chunk, reduced on device
        for i, names in bad:
            if runs is None or not bool(_params_finite(run_slice(state.sac, i))):
                names.append("SAC parameters")
    return [(i, names) for i, names in bad if names]


def _nonfinite_message(bad: list[tuple], c: int, steps: int, ckpts: list, runs: Optional[Runs]) -> str:
    if runs is None:
        good = ckpts[0].latest_step()
        where = (f"the last good checkpoint (env step {good}) under {ckpts[0].directory} is intact"
                 if good is not None else "no checkpoint had been written yet")
        return (f"non-finite {', '.join(bad[0][1])} in chunk {c} (env step {steps}); {where}: "
                f"lower the learning rates or check the demo")
    good = _common_step(ckpts)
    what = "; ".join(f"{', '.join(names)} in run {runs.ids[i]}" for i, names in bad)
    where = (f"the last good checkpoints (env step {good}) under {ckpts[0].directory.parent.parent}/run*/ "
             f"are intact" if good is not None else "no checkpoint had been written yet")
    return (f"non-finite {what}, chunk {c} (env step {steps}); {where}: lower the learning rates, "
            f"drop the sweep values of those runs or check the demo")


def _save_checkpoints(ckpts: list, steps: int, saved, runs: Optional[Runs], keep: int) -> None:
    if runs is None:
        ckpts[0].save(steps, saved)
        return
    for i, ck in enumerate(ckpts):
        ck.save(steps, run_slice(saved, i))
    for ck in ckpts:  # only now: a kill mid-way leaves every run with the previous step
        ck.prune(keep)


def _evaluate_runs(trainer, state, steps: int, runs: Optional[Runs]) -> list[dict]:
    """Each run's evaluation outputs on the host, with the keys of its own seed."""
    if runs is None:
        return [jax.device_get(trainer.evaluate(state, eval_key(trainer.cfg.seed, steps)))]
    keys = jnp.stack([eval_key(s, steps) for s in runs.seeds])
    ev = jax.device_get(runs.batched.evaluate(state, keys))
    return [{k: v[i] for k, v in ev.items()} for i in range(len(runs.seeds))]


def _evaluate(trainer, state, steps, demo_return) -> dict:
    return eval_row(_evaluate_runs(trainer, state, steps, None)[0], demo_return)


def _update_selection(selection: dict, row: dict) -> list[str]:
    """Records this evaluation in `selection`; returns the kinds (`KINDS`) whose model it now is:
    best ground-truth return (oracle), best relative reward (blind), and always the last."""
    kinds = []
    for kind, key in (("oracle", "eval/return"), ("blind", BLIND_KEY)):
        v = row.get(key)
        if v is None or not np.isfinite(v):
            continue
        if kind not in selection or v > selection[kind]["value"]:
            selection[kind] = {"value": v, "env_steps": row["env_steps"], **_scores(row)}
            kinds.append(kind)
    selection["last"] = {"env_steps": row["env_steps"], **_scores(row)}
    return [*kinds, "last"]


def _select(selection: dict, row: dict, state, best: dict) -> None:
    """Keeps the best-oracle (ground-truth return) and best-blind (relative reward) models."""
    for kind in _update_selection(selection, row):
        best[kind].save(row["env_steps"], selected_params(state))


def _select_runs(selections: list, rows: list, state, best: dict, kept: dict) -> None:
    """`_select` for R runs: each kind's checkpoint holds every run's own selected model,
    stacked, with `env_steps` [R] (when each was selected, -1 if not yet); `kept` is the
    host copy of those checkpoints, updated where runs improved."""
    kinds = [_update_selection(sel, row) for sel, row in zip(selections, rows)]
    params, steps = None, rows[0]["env_steps"]
    for kind in KINDS:
        mask = np.array([kind in k for k in kinds])
        if not mask.any():
            continue
        params = jax.device_get(selected_params(state)) if params is None else params
        new = {**params, "env_steps": np.full(len(mask), steps, np.int32)}
        old = kept.get(kind, {**params, "env_steps": np.full(len(mask), -1, np.int32)})
        kept[kind] = jax.tree_util.tree_map(
            lambda a, b: np.where(mask.reshape((-1,) + (1,) * (np.ndim(a) - 1)), a, b), new, old)
        best[kind].save(steps, kept[kind])


def _restore_kept(best: dict, state) -> dict:
    """The stacked selected models saved so far (a resumed sweep), on the host."""
    like = {**jax.eval_shape(selected_params, state),
            "env_steps": jax.ShapeDtypeStruct(state.env_steps.shape, jnp.int32)}
    return {k: jax.device_get(m.restore(None, like)) for k, m in best.items() if m.latest_step() is not None}


def _scores(row: dict) -> dict:
    """What a selected model is remembered by: its return, its success rate where there is one,
    and the same under each perturbed evaluation protocol."""
    keys = ("eval/return", SUCCESS_KEY, *(f"eval/{n}/{m}" for n in protocol_names(row) for m in ("return", "success_rate")))
    return {k: row[k] for k in keys if k in row}


def decrease_ratio(blind, oracle):
    """The paper's blind-selection decrease ratio (blind - oracle) / |oracle| (None if undefined)."""
    return None if oracle in (None, 0) or blind is None else (blind - oracle) / abs(oracle)


def summary_returns(selection: dict) -> dict:
    """Last / oracle / blind returns and the blind-selection decrease ratio (blind - oracle) / oracle;
    for envs with a success signal also the success rates of those models (`*_success_rate`)."""
    last = selection.get("last", {}).get("eval/return")
    oracle = selection.get("oracle", {}).get("eval/return")
    blind = selection.get("blind", {}).get("eval/return")
    out = {"last_return": last, "oracle_return": oracle, "blind_return": blind,
           "oracle_env_steps": selection.get("oracle", {}).get("env_steps"),
           "blind_env_steps": selection.get("blind", {}).get("env_steps"),
           "blind_decrease_ratio": decrease_ratio(blind, oracle)}
    if any(SUCCESS_KEY in v for v in selection.values() if isinstance(v, dict)):
        for k in ("last", "oracle", "blind"):
            out[f"{k}_success_rate"] = selection.get(k, {}).get(SUCCESS_KEY)
    names = protocol_names(selection.get("last", {}))
    if names:   # the selected models' returns under each perturbed protocol (selected nominally)
        out["robust"] = {n: {f"{k}_return": selection.get(k, {}).get(f"eval/{n}/return") for k in KINDS_ORDER}
                         for n in names}
        for n in names:
            if any(f"eval/{n}/success_rate" in v for v in selection.values() if isinstance(v, dict)):
                out["robust"][n].update({f"{k}_success_rate": selection.get(k, {}).get(f"eval/{n}/success_rate")
                                         for k in KINDS_ORDER})
    return out


KINDS_ORDER = ("last", "oracle", "blind")


@jax.jit
def _params_finite(tree):
    """True when every floating-point leaf of `tree` is finite (one scalar, computed on device)."""
    import jax.numpy as jnp

    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
              if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def _chunks_done(cfg, env_steps: int) -> int:
    return max(0, (env_steps - cfg.warmup_iterations * cfg.num_envs) // cfg.chunk_env_steps)
