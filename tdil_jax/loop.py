"""The short host loop between jitted chunks: evaluation, logging, checkpoints, progress.

Nothing here runs inside jit. One chunk = `cfg.chunk_env_steps` environment steps.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Optional

import jax
import numpy as np

from tdil_jax.checkpoint import Checkpointer, write_json
from tdil_jax.logger import MetricsLogger, Progress, plot_curves


class RunDirError(ValueError):
    """The run directory cannot be used as asked."""


@dataclasses.dataclass
class RunResult:
    state: object
    history: list           # one dict per evaluation
    out_dir: Path
    wall_clock_s: float
    compile_s: float


def eval_key(seed: int, env_steps: int):
    """Evaluation keys depend only on the seed and the step, not on the training stream."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 0x5EED), env_steps)


def run(trainer, out_dir: str | Path, *, resume: bool = False, quiet: bool = False,
        on_eval: Optional[Callable[[object, dict], dict]] = None,
        reference_return: Optional[float] = None, plot_keys=("eval/return",),
        run_info: Optional[dict] = None, deadline_s: Optional[float] = None) -> RunResult:
    """Trains to `cfg.total_env_steps`, writing metrics, checkpoints and a curve under out_dir.

    `on_eval(state, eval_out) -> dict` adds algorithm-specific evaluation metrics. With
    `deadline_s`, the run stops (evaluated and checkpointed) after the first chunk that ends
    past that many seconds; a later `resume=True` call continues it."""
    cfg = trainer.cfg
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not resume and any((out / d).is_dir() and any((out / d).iterdir()) for d in ("checkpoints", "policies")):
        raise RunDirError(f"run directory {str(out)!r} already holds checkpoints; resume it "
                          f"(--resume {out}) or choose another --out")
    ckpt = Checkpointer(out / "checkpoints", keep=cfg.keep_checkpoints)
    policies = Checkpointer(out / "policies", keep=None)
    t_start = time.time()
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed))
    if resume and ckpt.latest_step() is not None:
        state = ckpt.restore(None, abstract)
        compile_s = 0.0
    else:
        write_json(out / "config.json", {"format_version": 1, "config": cfg.to_dict(), **(run_info or {})})
        state = trainer.init(jax.random.PRNGKey(cfg.seed))
        state = trainer.prefill(state)
        jax.block_until_ready(state)
        compile_s = 0.0
    chunk0 = _chunks_done(cfg, int(state.env_steps))
    history: list[dict] = []
    logger = MetricsLogger(out)
    total = cfg.warmup_iterations * cfg.num_envs + cfg.num_chunks * cfg.chunk_env_steps
    last_ckpt = int(state.env_steps)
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
            if bad:
                logger.write(steps, row)
                raise FloatingPointError(
                    f"non-finite {', '.join(bad)} in chunk {c} (env step {steps}); the last good "
                    f"checkpoint under {ckpt.directory} is intact: lower the learning rates or check the demo")
            last = c == cfg.num_chunks - 1 or (
                deadline_s is not None and time.time() - t_start > deadline_s)
            postfix = {}
            if (c + 1) % (cfg.eval_every // cfg.chunk_env_steps) == 0 or last or c == chunk0:
                ev = jax.device_get(trainer.evaluate(state, eval_key(cfg.seed, steps)))
                row["eval/return"] = float(np.mean(ev["return"]))
                row["eval/return_std"] = float(np.std(ev["return"]))
                row["eval/length"] = float(np.mean(ev["length"]))
                if on_eval is not None:
                    row.update(on_eval(state, ev))
                history.append(dict(row))
                policies.save(steps, state.sac.actor_params)
                postfix["ret"] = row["eval/return"]
                if "eval/relative_reward" in row:
                    postfix["rel"] = row["eval/relative_reward"]
            for k_short, k in (("pos", "td/acc_pos"), ("easy", "td/acc_easy"), ("hard", "td/acc_hard")):
                if k in row:
                    postfix[k_short] = row[k]
            logger.write(steps, row)
            if steps - last_ckpt >= cfg.checkpoint_every or last:
                ckpt.save(steps, state)
                last_ckpt = steps
            bar.update(steps, **postfix)
            if last:
                break
    logger.close()
    wall = time.time() - t_start
    rows = [r for r in _read_rows(out) if "eval/return" in r]
    if rows:
        plot_curves(rows, out / "learning_curve.png", x="env_steps",
                    ys=plot_keys, title=f"{cfg.env}",
                    reference=None if reference_return is None else {"eval/return": reference_return})
    ckpt.close()
    policies.close()
    return RunResult(state=state, history=history, out_dir=out, wall_clock_s=wall, compile_s=compile_s)


def _chunks_done(cfg, env_steps: int) -> int:
    return max(0, (env_steps - cfg.warmup_iterations * cfg.num_envs) // cfg.chunk_env_steps)


def _read_rows(out: Path) -> list[dict]:
    p = out / "metrics.jsonl"
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
