"""What one program may vary per run: `--sweep FIELD=V1,V2,...` parsed, checked against the
config, and set in batched states.

Only dynamic settings can be swept, as config.py declares them (tdil_jax/config/hparams.py): the
coefficients in `state.hparams` (gamma, tau, disc_tau, alpha_pos, beta, bc_weight,
actor_filter; pwil_scale, pwil_sharpness for PWIL; the tuple multistep_weights, one value
written w1/w2/..., e.g. --sweep multistep_weights=1/0/0,0.5/0.3/0.2) and the learning rates,
which sit in the optax `inject_hyperparams` states. Static fields (shapes, loop lengths,
switches) change the compiled program: run them as separate programs (launch/static_sweep.sh).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.config import algorithms
from tdil_jax.config import hparams as hparams_lib
from tdil_jax.config import Config, ConfigError

# what one program may vary per run, all derived from config.py's declarations
SWEEPABLE = hparams_lib.sweepable()
TUPLE_FIELDS = hparams_lib.tuple_fields()   # one sweep value is written a/b/c


def check_sweepable(field: str) -> None:
    """Raises ConfigError unless `field` is a dynamic setting a batched run can vary."""
    dynamic = hparams_lib.dynamic_fields()
    if field not in {f.name for f in dataclasses.fields(Config)}:
        raise ConfigError(f"cannot sweep '{field}': unknown config field; sweepable: {', '.join(SWEEPABLE)}")
    if field not in dynamic:
        raise ConfigError(f"cannot sweep '{field}' in one program: it is static (it changes the compiled "
                          f"program: shapes, loop lengths or switches); run each value as a separate "
                          f"program instead (see launch/static_sweep.sh)")
    if field not in SWEEPABLE:  # declared `_fixed`, with the reason
        raise ConfigError(f"cannot sweep '{field}': {dynamic[field].metadata['why']}")


def value_columns(field: str, v) -> dict:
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
    used = hparams_lib.sweepable(algorithms.get(cfg.algo).learner)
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
    path = hparams_lib.lr_state_path(states, field)
    opt = hparams_lib.get_path(states, path)
    old = opt.hyperparams["learning_rate"]
    new = jnp.asarray(vals, old.dtype).reshape(old.shape)
    if hasattr(old, "sharding"):
        new = jax.device_put(new, old.sharding)
    opt = opt._replace(hyperparams={**opt.hyperparams, "learning_rate": new})
    return hparams_lib.replace_path(states, path, opt)


def swept_values(states, field: str) -> np.ndarray:
    """The per-run values of a sweepable field in `states` ([R])."""
    check_sweepable(field)
    if field in hparams_lib.of_kind("hparam"):
        return np.asarray(jax.device_get(states.hparams[field]))
    opt = hparams_lib.get_path(states, hparams_lib.lr_state_path(states, field))
    return np.asarray(jax.device_get(opt.hyperparams["learning_rate"]))
