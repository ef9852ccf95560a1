"""The short host loop between jitted chunks: evaluation, model selection, logging,
checkpoints, progress. Nothing here runs inside jit. One chunk = `cfg.chunk_env_steps`
environment steps.

Run directory:
  config.json         the config and a format version (written once, atomically)
  checkpoints/<step>  full train state (orbax; last `keep_checkpoints`), buffer included
                      unless `checkpoint_buffer` is off
  policies/<step>     actor parameters at each evaluation
  best_oracle/, best_blind/, best_last/   the policy (and discriminator) with the best
                      ground-truth return, with the best relative reward (blind selection,
                      SPEC §8), and of the last evaluation
  selection.json      the running best values, so a resumed run keeps selecting correctly
  metrics.jsonl/.csv, tb/, learning_curve.png
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from tdil_jax import buffer as buffer_lib
from tdil_jax.checkpoint import Checkpointer
from tdil_jax.io import write_json
from tdil_jax.logger import MetricsLogger, Progress
from tdil_jax.metrics import BLIND_KEY, SUCCESS_KEY, eval_row
from tdil_jax.plots import plot_curves

FORMAT_VERSION = 1


class RunDirError(ValueError):
    """The run directory cannot be used as asked."""


@dataclasses.dataclass
class RunResult:
    state: object
    history: list           # one dict per evaluation (this process)
    out_dir: Path
    wall_clock_s: float
    compile_s: float
    selection: dict         # best oracle / blind values and steps over the whole run


def eval_key(seed: int, env_steps: int):
    """Evaluation keys depend only on the seed and the step, not on the training stream."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0x5EED), env_steps)


def selected_params(state) -> dict:
    """What a selected model keeps: the actor and, for TDIL, the discriminator that scored it."""
    out = {"actor": state.sac.actor_params}
    if state.extra is not None and hasattr(state.extra, "disc_params"):
        out["disc"] = state.extra.disc_params
    return out


def _saved_state(cfg, state):
    return state if cfg.checkpoint_buffer else state.replace(buffer=None)


def restore_state(trainer, ckpt: Checkpointer, step=None):
    """The full train state of checkpoint `step` (latest if None)."""
    cfg = trainer.cfg
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed))
    state = ckpt.restore(step, _saved_state(cfg, abstract))
    if not cfg.checkpoint_buffer:
        # refill an empty buffer with a warm-up from the restored policy (not an exact resume)
        env_steps = state.env_steps
        empty = buffer_lib.init(cfg.buffer_size, abstract.buffer.data.obs.shape[-1],
                                abstract.buffer.data.action.shape[-1])
        state = trainer.prefill(state.replace(buffer=empty)).replace(env_steps=env_steps)
    return state


def run(trainer, out_dir: str | Path, *, resume: bool = False, quiet: bool = False,
        demo_return: Optional[float] = None,
        references: Optional[dict] = None, plot_keys=("eval/return",),
        run_info: Optional[dict] = None, deadline_s: Optional[float] = None) -> RunResult:
    """Trains to `cfg.total_env_steps`, writing metrics, checkpoints and curves under out_dir.

    Each evaluation's row is `metrics.eval_row` (with the relative reward used for blind
    selection when the trainer scores episodes, and the return normalised by `demo_return`
    when given). With `deadline_s`, the run stops
    (evaluated and checkpointed) after the first chunk that ends past that many seconds;
    `resume=True` continues a run from its last checkpoint, bit for bit when the buffer
    was checkpointed. `references` maps plotted keys to a dashed "demo" line."""
    cfg = trainer.cfg
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not resume and any((out / d).is_dir() and any((out / d).iterdir()) for d in ("checkpoints", "policies")):
        raise RunDirError(f"run directory {str(out)!r} already holds checkpoints; resume it "
                          f"(--resume {out}) or choose another --out")
    ckpt = Checkpointer(out / "checkpoints", keep=cfg.keep_checkpoints)
    policies = Checkpointer(out / "policies", keep=None)
    best = {k: Checkpointer(out / f"best_{k}", keep=1) for k in ("oracle", "blind", "last")}
    t_start = time.time()
    sel_path = out / "selection.json"
    if resume and ckpt.latest_step() is not None:
        state = restore_state(trainer, ckpt)
        selection = json.loads(sel_path.read_text()) if sel_path.exists() else {}
    else:
        write_json(out / "config.json", {"format_version": FORMAT_VERSION, "config": cfg.to_dict(),
                                         **(run_info or {})})
        state = trainer.prefill(trainer.init(jax.random.PRNGKey(cfg.seed)))
        jax.block_until_ready(state)
        selection = {}
    compile_s = 0.0
    chunk0 = _chunks_done(cfg, int(state.env_steps))
    history: list[dict] = []
    logger = MetricsLogger(out)
    total = cfg.warmup_iterations * cfg.num_envs + cfg.num_chunks * cfg.chunk_env_steps
    last_ckpt = int(state.env_steps)
    evals_every = cfg.eval_every // cfg.chunk_env_steps
    with Progress(total, quiet=quiet) as bar:
        bar.update(int(state.env_steps))
        for c in range(chunk0, cfg.num_chunks):
            t0 = time.time()
            state, metrics = trainer.train_chunk(state)
            metrics = jax.device_get(metrics)
            steps = int(state.env_steps)
            if c == chunk0:
                compile_s = time.time() - t0
            row = {"env_steps": steps, "grad_steps": int(state.grad_steps),
                   "time_s": time.time() - t_start, **{k: float(v) for k, v in metrics.items()}}
            bad = [k for k, v in metrics.items() if k != "train/return" and not np.isfinite(v)]
            if not bool(_params_finite(state.sac)):  # one flag per chunk, reduced on device
                bad.append("SAC parameters")
            if bad:
                logger.write(steps, row)
                logger.close()
                good = ckpt.latest_step()
                where = (f"the last good checkpoint (env step {good}) under {ckpt.directory} is intact"
                         if good is not None else "no checkpoint had been written yet")
                for m in (ckpt, policies, *best.values()):
                    m.close()
                raise FloatingPointError(
                    f"non-finite {', '.join(bad)} in chunk {c} (env step {steps}); {where}: "
                    f"lower the learning rates or check the demo")
            last = c == cfg.num_chunks - 1 or (deadline_s is not None and time.time() - t_start > deadline_s)
            postfix = {}
            if (c + 1) % evals_every == 0 or last or c == chunk0:
                row.update(_evaluate(trainer, state, steps, demo_return))
                history.append(dict(row))
                policies.save(steps, state.sac.actor_params)
                _select(selection, row, state, best)
                write_json(sel_path, selection)
                postfix["ret"] = row["eval/return"]
                if SUCCESS_KEY in row:
                    postfix["succ"] = row[SUCCESS_KEY]
                if BLIND_KEY in row:
                    postfix["rel"] = row[BLIND_KEY]
            for k_short, k in (("pos", "td/acc_pos"), ("easy", "td/acc_easy"), ("hard", "td/acc_hard")):
                if k in row:
                    postfix[k_short] = row[k]
            logger.write(steps, row)
            if steps - last_ckpt >= cfg.checkpoint_every or last:
                ckpt.save(steps, _saved_state(cfg, state))
                last_ckpt = steps
            bar.update(steps, **postfix)
            if last:
                break
    logger.close()
    wall = time.time() - t_start
    rows = [r for r in _read_rows(out) if "eval/return" in r]
    if rows:
        plot_curves(rows, out / "learning_curve.png", x="env_steps", ys=(*plot_keys, SUCCESS_KEY),
                    title=f"{cfg.env}", reference=references)
    for m in (ckpt, policies, *best.values()):
        m.close()
    return RunResult(state=state, history=history, out_dir=out, wall_clock_s=wall, compile_s=compile_s,
                     selection=selection)


def _evaluate(trainer, state, steps, demo_return) -> dict:
    ev = jax.device_get(trainer.evaluate(state, eval_key(trainer.cfg.seed, steps)))
    return eval_row(ev, demo_return)


def _select(selection: dict, row: dict, state, best: dict) -> None:
    """Keeps the best-oracle (ground-truth return) and best-blind (relative reward) models."""
    for kind, key in (("oracle", "eval/return"), ("blind", BLIND_KEY)):
        v = row.get(key)
        if v is None or not np.isfinite(v):
            continue
        if kind not in selection or v > selection[kind]["value"]:
            best[kind].save(row["env_steps"], selected_params(state))
            selection[kind] = {"value": v, "env_steps": row["env_steps"], **_scores(row)}
    best["last"].save(row["env_steps"], selected_params(state))
    selection["last"] = {"env_steps": row["env_steps"], **_scores(row)}


def _scores(row: dict) -> dict:
    """What a selected model is remembered by: its return, and its success rate where there is one."""
    return {k: row[k] for k in ("eval/return", SUCCESS_KEY) if k in row}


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
    return out


@jax.jit
def _params_finite(tree):
    """True when every floating-point leaf of `tree` is finite (one scalar, computed on device)."""
    import jax.numpy as jnp

    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
              if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def _chunks_done(cfg, env_steps: int) -> int:
    return max(0, (env_steps - cfg.warmup_iterations * cfg.num_envs) // cfg.chunk_env_steps)


def _read_rows(out: Path) -> list[dict]:
    p = out / "metrics.jsonl"
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
