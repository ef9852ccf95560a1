"""The registry of imitation learners: what the generic modules (loop, train, sweep,
evaluate) need of each one, so that none of them names an algorithm.

Each algorithm's module registers one `Algorithm` when it is imported; `BUILTIN` says which
module holds each shipped one, so that a config can name it before anything heavy is
imported. A learner defined elsewhere (a notebook, a test) calls `register` itself."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Callable, Optional

# the registry line of each shipped algorithm: its name -> the module that registers it
BUILTIN = {"tdil": "tdil_jax.agent.tdil", "bc": "tdil_jax.baselines.bc", "gail": "tdil_jax.baselines.gail",
           "pwil": "tdil_jax.baselines.pwil"}
# the coefficient sets a Config field's `reads` may name (`Algorithm.learner`): plain SAC on the
# env's reward (experts, and learners that add nothing to it) and each shipped algorithm's own
LEARNERS = ("sac", *BUILTIN)


def _nothing(cfg, obs_size: int, action_size: int) -> dict:
    return {}


def _never(cfg) -> bool:
    return False


def _no_cost(cfg, obs_size: int, action_size: int, n_expert: int, mlp_flops) -> tuple[float, float]:
    return 0.0, 0.0


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """One imitation learner, as the rest of the package sees it."""
    name: str                  # `Config.algo` / --algo
    make_trainer: Callable     # (cfg, demo, env=None) -> trainer.Trainer (its `selected` says what a
                               # selected model keeps beside the actor)
    learner: str               # the coefficient set its program reads (`reads` in config.py's declarations)
    rebuild: Callable = _nothing   # (cfg, obs_size, action_size) -> the extra selected params, freshly
                                   # built by the training factory (the shapes to restore them into)
    scorer: Optional[Callable] = None  # (cfg, obs_size, action_size) -> (score_fn, params_of): blind
                                       # selection's episode score and its params from (selected params,
                                       # the demo's next states); None: no blind selection
    plot_keys: tuple = ("train/return",)   # learning-curve panels after the normalised return
    progress: tuple = ()       # (label, metric key) pairs shown on the progress bar
    variants: tuple = ()       # names of its variants (--variant); a run is known by one of them
    resumable: bool = True     # `train --resume` may continue its runs
    reward_path: bool = False  # its reward reads `Config.reward_path` (pairs of states through D)
    trains_gail: Callable = _never   # cfg -> whether its program trains a GAIL discriminator (`Config.has_gail`)
    update_cost: Callable = _no_cost   # (cfg, obs_size, action_size, n_expert, mlp_flops) -> (MLP FLOPs
                                       # and (s', s_e) reward pairs per update beyond SAC's; cpu_note)

    def method(self, cfg) -> str:
        """The name a run of `cfg` is known by: its variant, or the algorithm's name."""
        return cfg.variant if self.variants else self.name

    @property
    def methods(self) -> tuple:
        """The names its runs are known by (`Config.method`, `algo` in a run's config.json)."""
        return self.variants or (self.name,)


_REGISTERED: dict[str, Algorithm] = {}


def register(algo: Algorithm) -> Algorithm:
    """Makes `algo` available as `Config.algo == algo.name` (replacing one of that name)."""
    _REGISTERED[algo.name] = algo
    return algo


def names() -> tuple[str, ...]:
    """Every algorithm a config may name: the shipped ones, then those registered since."""
    return (*BUILTIN, *(n for n in _REGISTERED if n not in BUILTIN))


def get(name: str) -> Algorithm:
    """The registered algorithm `name` (its module imported first if it is a shipped one)."""
    if name not in _REGISTERED and name in BUILTIN:
        importlib.import_module(BUILTIN[name])
    if name not in _REGISTERED:
        raise KeyError(f"unknown algorithm {name!r}; known: {', '.join(names())}")
    return _REGISTERED[name]


def resumable_methods() -> tuple[str, ...]:
    """The recorded `algo` of the runs `train --resume` may continue: every resumable algorithm's methods."""
    return tuple(m for a in map(get, names()) if a.resumable for m in a.methods)


def by_method(method: str) -> Optional[Algorithm]:
    """The algorithm whose runs are known as `method` (a run's recorded `algo`), or None (an expert)."""
    return next((a for a in map(get, names()) if method in a.methods), None)


def make_trainer(cfg, demo, env=None):
    """The trainer of `cfg.algo` for a loaded demo."""
    return get(cfg.algo).make_trainer(cfg, demo, env)
