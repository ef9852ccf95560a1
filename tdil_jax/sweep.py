"""Seeds and sweeps in one program: R runs of one `Trainer` batched over a leading run axis.

    bt = make_batched(trainer, R)
    states = bt.prefill(bt.init(run_keys(cfg.seed, R)))     # every leaf [R, ...]
    states = apply_sweep(states, "beta", [0.0, 0.1, ...])    # per-run dynamic settings
    states = shard_runs(states)                              # run axis across local devices
    states, metrics = bt.train_chunk(states)                 # metrics [R]

Only dynamic settings can be swept, as config.py declares them (tdil_jax/hparams.py): the
coefficients in `state.hparams` (gamma, tau, disc_tau, alpha_pos, beta, bc_weight,
actor_filter; pwil_scale, pwil_sharpness for PWIL; the tuple multistep_weights, one value
written w1/w2/..., e.g. --sweep multistep_weights=1/0/0,0.5/0.3/0.2) and the learning rates,
which sit in the optax `inject_hyperparams` states. Static fields (shapes, loop lengths,
switches) change the compiled program: run them as separate programs (launch/static_sweep.sh).

`run_sweep` is the program of the `--seeds/--sweep` command line: `loop.run` drives the
batched trainer (one metrics row per run and chunk with `seed=` the run's id, a checkpoint
per run under out/run{i}/checkpoints, stacked selected models, resume), then the results
table (results.json) of mean +- std over seeds per sweep value.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax import hparams as hparams_lib
from tdil_jax import loop
from tdil_jax.algorithms import make_trainer
from tdil_jax.config import Config, ConfigError
from tdil_jax.demos import load_for
from tdil_jax.io import write_json
from tdil_jax.logger import read_jsonl
from tdil_jax.loop import decrease_ratio, run_slice  # noqa: F401 (run_slice: part of this module's API)
from tdil_jax.metrics import BLIND_KEY, SUCCESS_KEY, robust_panel
from tdil_jax.plots import plot_curves
from tdil_jax.protocols import metric_names as protocol_names
from tdil_jax.trainer import iterations_done

# what one program may vary per run, all derived from config.py's declarations
SWEEPABLE = hparams_lib.sweepable()
TUPLE_FIELDS = hparams_lib.tuple_fields()   # one sweep value is written a/b/c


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


# --- sweeps ----------------------------------------------------------------------------

def _refuse(field: str, why: str):
    raise ConfigError(f"cannot sweep '{field}' in one program: {why}; run each value as a separate "
                      f"program instead (see launch/static_sweep.sh)")


def check_sweepable(field: str) -> None:
    """Raises ConfigError unless `field` is a dynamic setting a batched run can vary."""
    if field not in {f.name for f in dataclasses.fields(Config)}:
        raise ConfigError(f"cannot sweep '{field}': unknown config field; sweepable: {', '.join(SWEEPABLE)}")
    if field not in hparams_lib.dynamic_fields():
        _refuse(field, "it is static (it changes the compiled program: shapes, loop lengths or switches)")
    if field not in SWEEPABLE:  # declared `_fixed`, with the reason
        raise ConfigError(f"cannot sweep '{field}': {hparams_lib.declaration(field)['why']}")


def format_value(v, sep: str = "/") -> str:
    """A sweep value as text: 0.1 -> '0.1', (1, 0.5) -> '1/0.5' (`sep` between components)."""
    if isinstance(v, (tuple, list)):
        return sep.join(f"{x:g}" for x in v)
    return f"{v:g}"


def _value_columns(field: str, v) -> dict:
    """The metrics columns of a run's sweep value (one per component of a tuple value)."""
    if isinstance(v, (tuple, list)):
        return {f"sweep/{field}/{j}": float(x) for j, x in enumerate(v)}
    return {f"sweep/{field}": float(v)}


def parse_sweep(spec: str) -> tuple[str, list]:
    """'beta=0,0.1,0.5' -> ('beta', [0.0, 0.1, 0.5]); a tuple field's values are written
    a/b/c: 'multistep_weights=1/0/0,0.5/0.5/0' -> [(1, 0, 0), (0.5, 0.5, 0)]. Refuses
    static or unknown fields."""
    if not isinstance(spec, str) or "=" not in spec:
        raise ConfigError(f"--sweep {spec!r}: expected FIELD=V1,V2,..., e.g. --sweep beta=0,0.1,0.5")
    field, vals = (s.strip() for s in spec.split("=", 1))
    check_sweepable(field)
    try:
        values = [tuple(float(x) for x in v.split("/")) if field in TUPLE_FIELDS else float(v)
                  for v in vals.replace(" ", "").split(",") if v != ""]
    except ValueError:
        how = " (each value a/b/... with one number per k)" if field in TUPLE_FIELDS else ""
        raise ConfigError(f"--sweep {spec!r}: values must be numbers separated by commas{how}") from None
    if not values:
        raise ConfigError(f"--sweep {spec!r}: give at least one value, e.g. {field}=0.1,0.5")
    if len(set(values)) != len(values):
        raise ConfigError(f"--sweep {spec!r}: values repeat")
    if not all(math.isfinite(x) for v in values for x in (v if isinstance(v, tuple) else (v,))):
        raise ConfigError(f"--sweep {spec!r}: values must be finite")
    return field, values


def sweep_config(cfg: Config, field: str, values: Sequence[float]) -> Config:
    """The config the trainer is built with: each value validated; for beta / bc_weight the
    largest value, so GAIL / BC are in the program whenever any run needs them."""
    check_sweepable(field)
    used = hparams_lib.sweepable(cfg.algo)
    if field not in used:
        raise ConfigError(f"cannot sweep '{field}' with --algo {cfg.algo} (it does not use that setting); "
                          f"the ones it uses: {', '.join(used)}")
    for v in values:
        # validates the value (ConfigError)
        dataclasses.replace(cfg, **{field: tuple(v) if field in TUPLE_FIELDS else float(v)})
    if hparams_lib.declaration(field)["switch"]:
        cfg = dataclasses.replace(cfg, **{field: float(max(values))})
    why = hparams_lib.why_absent(cfg, field)
    if why is not None:
        raise ConfigError(f"cannot sweep '{field}' with this config: {why}")
    return cfg


def apply_sweep(states, field: str, values_per_run):
    """Sets `field` per run: `values_per_run` has one value per run (leading axis of states)."""
    check_sweepable(field)
    vals = np.asarray(values_per_run, np.float32)
    vals = vals.reshape(vals.shape[0], -1) if field in TUPLE_FIELDS else vals.reshape(-1)
    R = jax.tree_util.tree_leaves(states)[0].shape[0]
    if vals.shape[0] != R:
        raise ValueError(f"apply_sweep: {vals.shape[0]} values for {R} runs")
    if field in hparams_lib.of_kind("hparam"):
        if field not in states.hparams:
            raise ConfigError(f"cannot sweep '{field}': this trainer has no such setting "
                              f"(it has {', '.join(sorted(states.hparams))})")
        old = states.hparams[field]
        if vals.shape != old.shape:
            raise ConfigError(f"cannot sweep '{field}': values of shape {vals.shape[1:]} for a setting "
                              f"of shape {old.shape[1:]} (one weight per k of multistep_ks)")
        new = jnp.asarray(vals, old.dtype)
        if hasattr(old, "sharding"):
            new = jax.device_put(new, old.sharding)
        return states.replace(hparams={**states.hparams, field: new})
    path = _lr_path(states, field)
    opt = hparams_lib.get_path(states, path)
    old = opt.hyperparams["learning_rate"]
    new = jnp.asarray(vals, old.dtype).reshape(old.shape)
    if hasattr(old, "sharding"):
        new = jax.device_put(new, old.sharding)
    opt = opt._replace(hyperparams={**opt.hyperparams, "learning_rate": new})
    return hparams_lib.replace_path(states, path, opt)


def _lr_path(states, field: str) -> tuple[str, ...]:
    """Where the optimiser state holding learning rate `field` sits in `states`."""
    paths = hparams_lib.lr_state_paths(states)
    if field not in paths:
        why = hparams_lib.declaration(field)["when"]
        raise ConfigError(f"cannot sweep '{field}': this trainer has no optimiser with that learning rate"
                          + ("" if why is None else f" ({why[1]})"))
    return paths[field]


def swept_values(states, field: str) -> np.ndarray:
    """The per-run values of a sweepable field in `states` ([R])."""
    check_sweepable(field)
    if field in hparams_lib.of_kind("hparam"):
        return np.asarray(jax.device_get(states.hparams[field]))
    opt = hparams_lib.get_path(states, _lr_path(states, field))
    return np.asarray(jax.device_get(opt.hyperparams["learning_rate"]))


# --- devices ---------------------------------------------------------------------------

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


# --- results ---------------------------------------------------------------------------

def run_returns(rows: list[dict], demo_return: float, blind_key: str = "eval/relative_reward") -> dict:
    """Final, oracle-best and blind-best returns of one run's eval rows, and normalised ones."""
    ev = [r for r in rows if "eval/return" in r]
    if not ev:
        return {}
    final = ev[-1]["eval/return"]
    oracle = max(r["eval/return"] for r in ev)
    scored = [r for r in ev if r.get(blind_key) is not None and np.isfinite(r[blind_key])]
    blind_row = max(scored, key=lambda r: r[blind_key]) if scored else None  # first max wins
    blind = None if blind_row is None else blind_row["eval/return"]
    out = {"final_return": final, "oracle_return": oracle, "blind_return": blind,
           "blind_env_steps": None if blind_row is None else blind_row["env_steps"],
           "blind_decrease_ratio": decrease_ratio(blind, oracle)}
    for k in ("final", "oracle", "blind"):
        v = out[f"{k}_return"]
        out[f"{k}_normalized"] = None if v is None else v / demo_return
    if SUCCESS_KEY in ev[-1]:  # envs with a success signal (door)
        out["final_success_rate"] = ev[-1][SUCCESS_KEY]
    oracle_row = max(ev, key=lambda r: r["eval/return"])   # first max wins, as above
    rows_of = {"final": ev[-1], "oracle": oracle_row, "blind": blind_row}
    robust = {}
    for name in protocol_names(ev[-1]):   # the nominally selected models, perturbed
        robust[name] = {f"{k}_normalized": None if r is None or f"eval/{name}/return" not in r
                        else r[f"eval/{name}/return"] / demo_return for k, r in rows_of.items()}
    if robust:
        out["robust"] = robust
    return out


def _mean_std(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(np.mean(xs)), "std": float(np.std(xs)), "n": len(xs)}


def summarize(rows: list[dict], runs: list[dict], demo_return: float, field: Optional[str]) -> list[dict]:
    """One entry per sweep value: mean +- std over its seeds of the normalised returns."""
    by_run: dict[int, list] = {}
    for r in rows:
        by_run.setdefault(r["seed"], []).append(r)
    groups: dict[Any, list] = {}
    for run in runs:
        res = run_returns(sorted(by_run.get(run["run"], []), key=lambda r: r["env_steps"]), demo_return)
        run.update(res)
        groups.setdefault(run["value"], []).append(run)
    table = []
    for value, rs in groups.items():
        entry = {"field": field, "value": value, "runs": [r["run"] for r in rs]}
        for k in ("final", "oracle", "blind"):
            entry[f"{k}_normalized"] = _mean_std([r.get(f"{k}_normalized") for r in rs])
        if any("final_success_rate" in r for r in rs):
            entry["final_success_rate"] = _mean_std([r.get("final_success_rate") for r in rs])
        names = [n for n in rs[0].get("robust", {})]
        if names:
            entry["robust"] = {n: {f"{k}_normalized": _mean_std([r.get("robust", {}).get(n, {}).get(f"{k}_normalized")
                                                                 for r in rs]) for k in ("final", "oracle", "blind")}
                               for n in names}
        table.append(entry)
    return table


def format_table(table: list[dict], field: Optional[str]) -> str:
    def f(ms):
        return "-" if ms["mean"] is None else f"{ms['mean']:.3f} ± {ms['std']:.3f}"

    names = list(table[0].get("robust", {})) if table else []   # perturbed protocols: final model
    head = (f"{field or 'runs':>12}  {'seeds':>5}  {'final':>15}  {'oracle':>15}  {'blind':>15}"
            + "".join(f"  {n:>18}" for n in names))
    lines = [head, "-" * len(head)]
    for e in table:
        v = "-" if e["value"] is None else format_value(e["value"])
        lines.append(f"{v:>12}  {len(e['runs']):>5}  {f(e['final_normalized']):>15}  "
                     f"{f(e['oracle_normalized']):>15}  {f(e['blind_normalized']):>15}"
                     + "".join(f"  {f(e['robust'][n]['final_normalized']):>18}" for n in names))
    return "\n".join(lines)


# --- the command line's program --------------------------------------------------------

def saved_sweep(saved: dict) -> tuple[int, Optional[tuple]]:
    """(seeds, (field, values) or None) of the sweep whose config.json is `saved`."""
    sw = saved.get("sweep")
    if sw is None:
        return int(saved["seeds"]), None
    field = sw["field"]
    return int(saved["seeds"]), (field, [tuple(v) if field in TUPLE_FIELDS else v for v in sw["values"]])


def run_sweep(cfg: Config, out_dir, seeds: int = 1, sweep: Optional[str | tuple] = None,
              quiet: bool = False, env_and_demo=None, devices=None, *, resume: bool = False,
              deadline_s: Optional[float] = None, batched: Optional[BatchedTrainer] = None) -> dict:
    """Trains seeds x len(values) runs of `cfg.algo` in one program (`loop.run` over the run
    axis: metrics, resume, selected models, deadline and NaN guard as for one run); writes
    and returns the results table (results.json).

    Run i has sweep value values[i // seeds] and seed cfg.seed + i % seeds: its training
    key is PRNGKey(that seed) and its evaluation keys are `loop.eval_key(that seed, step)`,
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
        batched = make_batched(make_trainer(cfg, demo, env), R)
    elif batched.num_runs != R or batched.trainer.cfg != cfg:
        raise ValueError("run_sweep: `batched` was built for another config or number of runs")
    seed_of = run_seeds(cfg.seed, seeds, len(values), proc)
    runs = [{"run": run_ids[i], "seed_index": i % seeds, "seed": seed_of[i], "value": values[i // seeds]}
            for i in range(R)]

    def init():
        states = batched.init(seed_keys(seed_of))
        if field is not None:
            states = apply_sweep(states, field, [values[i // seeds] for i in range(R)])
        return place(states)

    def place(states):
        if n_dev > 1 or devices is not None:
            return shard_runs(states, devices)
        # one device: every leaf uncommitted, as init leaves them (apply_sweep commits the few it
        # sets), so fresh, swept and restored states run one compiled program
        return jax.tree_util.tree_map(
            lambda x: jnp.asarray(np.asarray(x)) if getattr(x, "committed", False) else x, states)

    columns = [{} if field is None else _value_columns(field, values[i // seeds]) for i in range(R)]
    res = loop.run(batched.trainer, out, runs=loop.Runs(batched, seed_of, run_ids, columns, init, place),
                   resume=resume, quiet=quiet, demo_return=demo_return, deadline_s=deadline_s,
                   plot_keys=tuple(k for k in ("eval/normalized_return", robust_panel(cfg.eval_protocols),
                                               "eval/relative_reward") if k),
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
                        ys=("eval/normalized_return", "eval/relative_reward", SUCCESS_KEY),
                        title=f"{cfg.env}: {field}={format_value(v)}, {seeds} seeds",
                        reference={"eval/normalized_return": 1.0})
    text = format_table(table, field)
    results["table_text"] = text
    print(f"normalised returns (by the demo's return {demo_return:.1f}), mean ± std over seeds:\n{text}",
          file=sys.stderr)
    return results
