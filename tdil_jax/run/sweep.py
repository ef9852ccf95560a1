"""The `--seeds/--sweep` program: seeds x sweep values as R runs of one vmapped, device-sharded
program (tdil_jax/run/batching.py, tdil_jax/run/sweep_spec.py) driven by `loop.run` (one metrics row
per run and chunk with `seed=` the run's id, a checkpoint per run under out/run{i}/checkpoints,
stacked selected models, resume), then the results table (results.json) of mean +- std over
seeds per sweep value (tdil_jax/run/results.py).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from tdil_jax.config import algorithms
from tdil_jax.run import loop
from tdil_jax.run.batching import BatchedTrainer, make_batched, placer, run_seeds, seed_keys
from tdil_jax.config import Config, ConfigError
from tdil_jax.demos import load_for
from tdil_jax.io import write_json
from tdil_jax.io.logger import read_jsonl
from tdil_jax.run.metrics import BLIND_KEY, SUCCESS_KEY, robust_panel
from tdil_jax.io.plots import plot_curves
from tdil_jax.run.results import format_table, format_value, summarize
from tdil_jax.run.runs import Runs
from tdil_jax.run.sweep_spec import apply_sweep, parse_sweep, sweep_config, value_columns


def run_sweep(cfg: Config, out_dir, seeds: int = 1, sweep: Optional[str | tuple] = None,
              quiet: bool = False, env_and_demo=None, devices=None, *, resume: bool = False,
              deadline_s: Optional[float] = None, batched: Optional[BatchedTrainer] = None) -> dict:
    """Trains seeds x len(values) runs of `cfg.algo` in one program (`loop.run` over the run
    axis: metrics, resume, selected models, deadline and NaN guard as for one run); writes
    and returns the results table (results.json).

    Run i has sweep value values[i // seeds] and seed cfg.seed + i % seeds: its training
    key is PRNGKey(that seed) and its evaluation keys are `runs.eval_key(that seed, step)`,
    exactly those of the single run with `--seed` that seed (see `run_seeds`). Metrics rows
    carry seed=i (the run index) and the swept value as `sweep/<field>`; `runs` in
    config.json / results.json gives each run's seed. `resume` continues the sweep in
    out_dir from the newest checkpoint all its runs hold. With several processes
    (jax.distributed), each process trains its own block of runs of the global
    R x process_count under out/process{p}, process p on seeds cfg.seed + p*seeds + ....
    `batched` is an already compiled `make_batched(make_trainer(cfg, ...), R)` to reuse."""
    if not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"--seeds {seeds!r}: must be a positive integer")
    if sweep is None:
        field, values = None, [None]
    else:
        field, values = parse_sweep(sweep) if isinstance(sweep, str) else (sweep[0], list(sweep[1]))
        cfg = sweep_config(cfg, field, values)
    R = seeds * len(values)
    n_dev = len(jax.local_devices() if devices is None else devices)
    if R % n_dev:
        raise ConfigError(f"{R} runs ({seeds} seeds x {len(values)} values) cannot be split evenly over "
                          f"{n_dev} devices; choose --seeds so that the number of runs is divisible by {n_dev}")
    n_proc, proc = jax.process_count(), jax.process_index()
    out = Path(out_dir)
    if n_proc > 1:
        out = out / f"process{proc}"
    run_ids = [proc * R + i for i in range(R)]
    env, demo = env_and_demo or load_for(cfg)
    demo_return = float(np.mean(demo.episode_return))
    if batched is None:
        batched = make_batched(algorithms.make_trainer(cfg, demo, env), R)
    elif batched.num_runs != R or batched.trainer.cfg != cfg:
        raise ValueError("run_sweep: `batched` was built for another config or number of runs")
    seed_of = run_seeds(cfg.seed, seeds, len(values), proc)
    runs = [{"run": run_ids[i], "seed_index": i % seeds, "seed": seed_of[i], "value": values[i // seeds]}
            for i in range(R)]

    place = placer(devices)

    def init():
        states = batched.init(seed_keys(seed_of))
        if field is not None:
            states = apply_sweep(states, field, [values[i // seeds] for i in range(R)])
        return place(states)

    columns = [{} if field is None else value_columns(field, values[i // seeds]) for i in range(R)]
    program = Runs(batched.trainer, seed_of, run_ids, columns, init, batched.prefill, batched.train_chunk,
                   batched.evaluate, place)
    res = loop.run(batched.trainer, out, runs=program, resume=resume, quiet=quiet, demo_return=demo_return,
                   deadline_s=deadline_s, progress=algorithms.get(cfg.algo).progress,
                   plot_keys=tuple(k for k in ("eval/normalized_return", robust_panel(cfg.eval_protocols),
                                               BLIND_KEY) if k),
                   references={"eval/normalized_return": 1.0},
                   title=f"{cfg.env}: {R} runs" + ("" if field is None else f", sweep over {field}"),
                   run_info={"algo": cfg.method, "demo_return": demo_return,
                             "demo": cfg.demo or f"shipped:{cfg.env}", "seeds": seeds,
                             "sweep": None if field is None else {"field": field, "values": values},
                             "runs": runs})
    ev_rows = [r for r in read_jsonl(out / "metrics.jsonl") if "eval/return" in r]
    table = summarize(ev_rows, runs, demo_return, field)
    results = {"env": cfg.env, "variant": cfg.method, "algo": cfg.algo, "demo_return": demo_return, "seeds": seeds,
               "sweep_field": field, "values": values, "num_runs": R,
               "env_steps": int(jax.device_get(res.state.env_steps)[0]),
               "wall_clock_s": res.wall_clock_s, "compile_s": res.compile_s,
               "devices": [str(d) for d in (jax.local_devices() if devices is None else devices)],
               "device_kind": str(jax.local_devices()[0].device_kind),
               "normalized_by": "demo return", "blind_key": BLIND_KEY,
               "table": table, "runs": runs, "preset": cfg.preset, "config": cfg.to_dict()}
    write_json(out / "results.json", results)
    if field is not None and len(values) > 1 and ev_rows:  # one figure per value: its seeds and their mean
        for v in values:
            ids = {run["run"] for run in runs if run["value"] == v}
            mine = [r for r in ev_rows if r["seed"] in ids]
            plot_curves(mine, out / f"learning_curve_{field}={format_value(v, '_')}.png", x="env_steps",
                        ys=("eval/normalized_return", BLIND_KEY, SUCCESS_KEY),
                        title=f"{cfg.env}: {field}={format_value(v)}, {seeds} seeds",
                        reference={"eval/normalized_return": 1.0})
    text = format_table(table, field)
    results["table_text"] = text
    print(f"normalised returns (by the demo's return {demo_return:.1f}), mean ± std over seeds:\n{text}",
          file=sys.stderr)
    return results
