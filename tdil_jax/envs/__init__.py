"""Environment registry: a name -> a brax `Env` with the reference settings (DESIGN "Environments").

MuJoCo tasks come from `brax.envs.get_environment(name, backend="mjx")`; hopper and walker2d
train and evaluate without unhealthy termination, ant and humanoid terminate when unhealthy.
`door` is Gymnasium-Robotics' AdroitHandDoor-v1 on MJX (tdil_jax.envs.door; its model files
come from the optional extra `tdil_jax[adroit]`). Cheap probe environments with known answers
share the registry for tests.
"""

from __future__ import annotations

from typing import Any, Callable

from tdil_jax.envs.batched import BatchedEnv, EnvState
from tdil_jax.envs import door, probe
from tdil_jax.envs.door import EnvUnavailableError

MJX_ENVS: dict[str, dict[str, Any]] = {
    "hopper": {"terminate_when_unhealthy": False},
    "walker2d": {"terminate_when_unhealthy": False},
    "halfcheetah": {},
    "ant": {"terminate_when_unhealthy": True},
    "humanoid": {"terminate_when_unhealthy": True},
}
# the tasks whose episodes end when the body is unhealthy (`Config.train_terminate` can switch
# it off for training)
TERMINATING_ENVS: tuple[str, ...] = tuple(n for n, kw in MJX_ENVS.items() if kw.get("terminate_when_unhealthy"))
# the tasks with a health condition at all: their unhealthy termination can be switched either
# way (`Config.unhealthy_termination` turns it on for hopper / walker2d)
HEALTH_ENVS: tuple[str, ...] = tuple(n for n, kw in MJX_ENVS.items() if "terminate_when_unhealthy" in kw)
# environments of this package's own, built by a factory (no settings)
OWN_ENVS: dict[str, Callable[[], Any]] = {"door": door.AdroitDoor}
PROBE_ENVS: dict[str, Callable[[], Any]] = {
    "point": probe.PointMass,
    "probe_const": probe.ProbeConst,
    "probe_discount": probe.ProbeDiscount,
    "probe_action": probe.ProbeAction,
}
KNOWN_ENVS: tuple[str, ...] = tuple(MJX_ENVS) + tuple(OWN_ENVS) + tuple(PROBE_ENVS)


class UnknownEnvError(ValueError):
    """Raised for an environment name that is not in the registry."""


def env_kwargs(name: str) -> dict[str, Any]:
    """The settings the product uses for `name` (recorded in demo metadata)."""
    _check(name)
    return dict(MJX_ENVS.get(name, {}))


# envs whose reset takes a noise scale (the `reset_noise` evaluation protocol, tdil_jax.envs.protocols)
RESET_NOISE_ENVS: tuple[str, ...] = (*MJX_ENVS, "point")


def make_env(name: str, reset_noise_scale: float | None = None, terminate: bool | None = None,
             ctrl_cost_weight: float | None = None):
    """Builds the environment `name` with the reference settings; `reset_noise_scale` replaces
    the env's own reset noise (only for RESET_NOISE_ENVS; the `reset_noise` protocol);
    `terminate` replaces the registry's unhealthy termination (None: keep it; False keeps a
    TERMINATING_ENVS episode going when the body is unhealthy, True ends a hopper / walker2d
    episode there); `ctrl_cost_weight` replaces a MuJoCo task's action-cost weight (an
    expert's training shaping)."""
    _check(name)
    if ctrl_cost_weight is not None and name not in MJX_ENVS:
        raise UnknownEnvError(f"environment {name!r} has no ctrl_cost_weight to replace "
                              f"(those that have: {', '.join(MJX_ENVS)})")
    if terminate is False and name not in TERMINATING_ENVS:
        raise UnknownEnvError(f"environment {name!r} has no unhealthy termination to switch off "
                              f"(those that have: {', '.join(TERMINATING_ENVS)})")
    if terminate and name not in HEALTH_ENVS:
        raise UnknownEnvError(f"environment {name!r} has no health condition to terminate on "
                              f"(those that have: {', '.join(HEALTH_ENVS)})")
    noise = {} if reset_noise_scale is None else {"reset_noise_scale": float(reset_noise_scale)}
    if noise and name not in RESET_NOISE_ENVS:
        raise UnknownEnvError(f"environment {name!r} has no reset-noise scale; the reset_noise protocol "
                              f"runs on {', '.join(RESET_NOISE_ENVS)} (random_start runs on any env)")
    if name in PROBE_ENVS:
        return PROBE_ENVS[name](**noise)
    if name in OWN_ENVS:
        return OWN_ENVS[name]()
    from brax import envs as brax_envs

    kwargs = {**MJX_ENVS[name], **({} if terminate is None else {"terminate_when_unhealthy": bool(terminate)}),
              **({} if ctrl_cost_weight is None else {"ctrl_cost_weight": float(ctrl_cost_weight)})}
    return brax_envs.get_environment(name, backend="mjx", **kwargs, **noise)


def task_env(cfg, reset_noise_scale: float | None = None):
    """The env a run of `cfg` is evaluated, selected and compared with its demo on: the
    registry's, ending when unhealthy under `unhealthy_termination="train+eval"`."""
    return make_env(cfg.env, reset_noise_scale, terminate=True if cfg.unhealthy_termination == "train+eval" else None)


def train_terminate(cfg) -> bool | None:
    """The `make_env(terminate=)` of a run's training envs: None (the task's form), False under
    `train_terminate=false`, True under `unhealthy_termination` "train" or "train+eval"."""
    if not cfg.train_terminate:
        return False
    return True if cfg.unhealthy_termination in ("train", "train+eval") else None


def _check(name: str) -> None:
    if name not in KNOWN_ENVS:
        raise UnknownEnvError(f"unknown environment {name!r}; known: {', '.join(KNOWN_ENVS)}")


__all__ = ["BatchedEnv", "EnvState", "EnvUnavailableError", "HEALTH_ENVS", "KNOWN_ENVS", "RESET_NOISE_ENVS",
           "UnknownEnvError", "env_kwargs", "make_env", "task_env", "train_terminate", "TERMINATING_ENVS"]
