"""The dynamic settings of a run, as the compiled program reads them, derived from config.py.

Every non-static `Config` field is declared once, in config.py, as `_hp` (a coefficient),
`_lr` (a learning rate) or `_fixed` (not variable per run, with the reason). From that:
  * `build(cfg, learner)` is the `Hparams` of `TrainState.hparams`: one float32 leaf per
    `_hp` field the learner reads, keyed by the field's name (the dynamic fields are the
    pytree's leaves; static ones are closed over by the trainer's factories);
  * a learning rate lives in its optimiser's optax `inject_hyperparams` state; the train-state
    dataclass field holding that state is declared `opt_state_of("<field>")`, and
    `lr_state_paths` finds every one in a state;
  * `sweepable(learner)` is what one program may vary per run (tdil_jax/run/sweep_spec.py).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.config import LEARNERS, Config, ConfigError

# field name -> float32 array ([] or, for a tuple field, [len]): what `hp["gamma"]` reads
Hparams = dict[str, jax.Array]


def dynamic_fields() -> dict[str, dataclasses.Field]:
    """Config's non-static fields by name, in declaration order."""
    return {f.name: f for f in dataclasses.fields(Config) if not f.metadata["static"]}


def declaration(name: str) -> dict:
    """The metadata a dynamic field was declared with (KeyError for static or unknown names)."""
    return dynamic_fields()[name].metadata


def sweepable(learner: Optional[str] = None) -> tuple[str, ...]:
    """The `_hp` and `_lr` fields (all of them, or those `learner` reads), in declaration order."""
    return tuple(n for n, f in dynamic_fields().items() if f.metadata["sweep"] is not None
                 and (learner is None or learner in f.metadata["reads"]))


def of_kind(kind: str) -> tuple[str, ...]:
    """The fields declared `_hp` (kind "hparam") or `_lr` (kind "lr")."""
    return tuple(n for n, f in dynamic_fields().items() if f.metadata["sweep"] == kind)


def tuple_fields() -> tuple[str, ...]:
    """Sweepable fields whose value is a tuple of numbers (one sweep value is written a/b/c)."""
    return tuple(n for n in sweepable() if isinstance(dynamic_fields()[n].default, tuple))


def why_absent(cfg: Config, name: str) -> Optional[str]:
    """Why `cfg`'s program has no `name` (its `when` condition fails), or None."""
    when = declaration(name)["when"]
    return None if when is None or getattr(cfg, when[0]) else when[1]


def build(cfg: Config, learner: str) -> Hparams:
    """The `TrainState.hparams` of `learner`'s program for `cfg`."""
    if learner not in LEARNERS:
        raise ValueError(f"unknown learner {learner!r}; known: {', '.join(LEARNERS)}")
    return {n: jnp.asarray(getattr(cfg, declaration(n)["value"] or n), jnp.float32)
            for n in of_kind("hparam")
            if learner in declaration(n)["reads"] and why_absent(cfg, n) is None}


# --- learning rates ---------------------------------------------------------------------

def opt_state_of(lr_field: str) -> Any:
    """A train-state dataclass field that holds the optax state of the optimiser whose
    learning rate is Config's `lr_field` (an `_lr` field): `actor_opt_state: Any =
    opt_state_of("actor_lr")`. Sweeps find the learning rate through this declaration."""
    if lr_field not in of_kind("lr"):
        raise ValueError(f"{lr_field!r} is not a learning rate of Config; those are {', '.join(of_kind('lr'))}")
    return struct.field(metadata={"lr_field": lr_field})


def lr_state_paths(state) -> dict[str, tuple[str, ...]]:
    """lr field -> attribute path (from `state`) of the optimiser state holding it, for every
    `opt_state_of` field of the nested dataclasses of `state` that holds a state (not None)."""
    out: dict[str, tuple[str, ...]] = {}

    def walk(obj, path):
        if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
            return
        for f in dataclasses.fields(obj):
            v, lr = getattr(obj, f.name), f.metadata.get("lr_field")
            if lr is None:
                walk(v, path + (f.name,))
            elif v is not None:
                if lr in out:
                    raise ValueError(f"two optimiser states declared for {lr}: {out[lr]} and {path + (f.name,)}")
                out[lr] = path + (f.name,)

    walk(state, ())
    return out


def lr_state_path(state, field: str) -> tuple[str, ...]:
    """Where the optimiser state holding learning rate `field` sits in `state` (a ConfigError
    that says why when this trainer has no such optimiser)."""
    paths = lr_state_paths(state)
    if field not in paths:
        why = declaration(field)["when"]
        raise ConfigError(f"cannot sweep '{field}': this trainer has no optimiser with that learning rate"
                          + ("" if why is None else f" ({why[1]})"))
    return paths[field]


def get_path(obj, path: tuple[str, ...]):
    for name in path:
        obj = getattr(obj, name)
    return obj


def replace_path(obj, path: tuple[str, ...], value):
    """`obj` with the attribute at `path` replaced (each dataclass on the way by `.replace`)."""
    if not path:
        return value
    return obj.replace(**{path[0]: replace_path(getattr(obj, path[0]), path[1:], value)})
