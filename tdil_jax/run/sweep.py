"""The one train flow, from a config to the run directory's files: one run (the single-run
layout) or seeds x sweep values as R runs of one vmapped, device-sharded program
(tdil_jax/run/batching.py, sweep_spec.py), both driven by `loop.run` (one metrics row per run
and chunk, R runs: with `seed=` the run's id and a checkpoint per run under out/run{i}/), then
the end-of-run report (report.json, tdil_jax/run/results.py): each run's selected models and
mean +- std over seeds per sweep value.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import jax
import numpy as np

from tdil_jax.config import Config, ConfigError, algorithms
from tdil_jax.demos import load_for
from tdil_jax.run import loop, results
from tdil_jax.run.batching import BatchedTrainer, make_batched, placer, run_seeds, seed_keys
from tdil_jax.run.metrics import plot_keys
from tdil_jax.run.rundir import RunDir
from tdil_jax.run.runs import Runs, one_run
from tdil_jax.run.sweep_spec import apply_sweep, parse_sweep, sweep_config, value_columns


def train(cfg: Config, out_dir, seeds: Optional[int] = None, sweep: Optional[str | tuple] = None,
          quiet: bool = False, env_and_demo=None, devices=None, *, resume: bool = False,
          deadline_s: Optional[float] = None, batched: Optional[BatchedTrainer] = None):
    """Trains `cfg.algo` and writes the report; returns (loop.RunResult, report dict).

    `seeds=None` and no `sweep`: one run, keyed by `cfg.seed`, in the single-run layout.
    Otherwise seeds x len(values) runs in one program: run i has sweep value values[i // seeds]
    and seed cfg.seed + i % seeds, its training key PRNGKey(that seed) and its evaluation keys
    `runs.eval_key(that seed, step)`, exactly those of the single run with `--seed` that seed
    (see `run_seeds`); its metrics rows carry seed=i (the run index) and the swept value as
    `sweep/<field>`. `resume` continues from the newest checkpoint every run holds. With several
    processes (jax.distributed), each process trains its own block of runs of the global
    R x process_count under out/process{p}, process p on seeds cfg.seed + p*seeds + ....
    `batched` is an already compiled `make_batched(make_trainer(cfg, ...), R)` to reuse."""
    single = seeds is None and sweep is None
    seeds = 1 if seeds is None else seeds
    if not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"--seeds {seeds!r}: must be a positive integer")
    if sweep is None:
        field, values = None, [None]
    else:
        field, values = parse_sweep(sweep) if isinstance(sweep, str) else (sweep[0], list(sweep[1]))
        cfg = sweep_config(cfg, field, values)
    R = seeds * len(values)
    env, demo = env_and_demo or load_for(cfg)
    demo_return = float(np.mean(demo.episode_return))
    out, info = Path(out_dir), {"algo": cfg.method, "demo_return": demo_return, "demo": cfg.demo or f"shipped:{cfg.env}"}
    program, runs, out = _program(cfg, out, None if single else seeds, field, values, env, demo, devices, batched)
    keys = plot_keys(cfg)
    if single:
        title = cfg.env
    else:
        info.update(seeds=seeds, sweep=None if field is None else {"field": field, "values": values}, runs=runs)
        title = f"{cfg.env}: {R} runs" + ("" if field is None else f", sweep over {field}")
    res = loop.run(program.trainer, out, runs=program, resume=resume, quiet=quiet, demo_return=demo_return,
                   deadline_s=deadline_s, progress=algorithms.get(cfg.algo).progress, plot_keys=keys,
                   references={"eval/normalized_return": 1.0}, title=title, run_info=info)
    devs = jax.local_devices() if devices is None else devices
    report = results.report(
        {"env": cfg.env, "variant": cfg.method, "algo": cfg.algo, "demo_return": demo_return, "demo": info["demo"],
         "seeds": seeds, "values": values, "env_steps": int(program.take(jax.device_get(res.state.env_steps), 0)),
         "wall_clock_s": res.wall_clock_s, "compile_s": res.compile_s, "devices": [str(d) for d in devs],
         "device_kind": str(devs[0].device_kind), "preset": cfg.preset, "config": cfg.to_dict()},
        [dict(r) for r in runs], [res.selection] if single else res.selection, field)
    RunDir(out).write_report(report)
    return res, report


def _program(cfg, out: Path, seeds: Optional[int], field, values, env, demo, devices, batched):
    """(Runs, their entries, the directory) of one run (`seeds` None) or seeds x values batched runs."""
    if seeds is None:
        return one_run(algorithms.make_trainer(cfg, demo, env)), [{"run": None, "seed": cfg.seed, "value": None}], out
    R = seeds * len(values)
    n_dev = len(jax.local_devices() if devices is None else devices)
    if R % n_dev:
        raise ConfigError(f"{R} runs ({seeds} seeds x {len(values)} values) cannot be split evenly over "
                          f"{n_dev} devices; choose --seeds so that the number of runs is divisible by {n_dev}")
    n_proc, proc = jax.process_count(), jax.process_index()
    if n_proc > 1:
        out = out / f"process{proc}"
    run_ids = [proc * R + i for i in range(R)]
    if batched is None:
        batched = make_batched(algorithms.make_trainer(cfg, demo, env), R)
    elif batched.num_runs != R or batched.trainer.cfg != cfg:
        raise ValueError("train: `batched` was built for another config or number of runs")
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
    return (Runs(batched.trainer, seed_of, run_ids, columns, init, batched.prefill, batched.train_chunk,
                 batched.evaluate, place), runs, out)


def run_sweep(cfg: Config, out_dir, seeds: int = 1, sweep: Optional[str | tuple] = None, quiet: bool = False,
              env_and_demo=None, devices=None, *, resume: bool = False, deadline_s: Optional[float] = None,
              batched: Optional[BatchedTrainer] = None) -> dict:
    """`train` as R batched runs (even for one seed); returns the report and prints its table."""
    _, report = train(cfg, out_dir, seeds=seeds, sweep=sweep, quiet=quiet, env_and_demo=env_and_demo,
                      devices=devices, resume=resume, deadline_s=deadline_s, batched=batched)
    print(f"normalised returns (by the demo's return {report['demo_return']:.1f}), mean ± std over seeds:\n"
          f"{report['table_text']}", file=sys.stderr)
    return report
