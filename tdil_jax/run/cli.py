"""Shared command-line plumbing: config from preset + YAML + --set, and clean error exits."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import Any, Callable, Optional

from tdil_jax.config import Config, ConfigError, algorithms, load_yaml, make_config, named_configs, resolve_config


class UsageError(ValueError):
    """A bad command-line argument or path; the message says what to do."""


def add_config_args(p: argparse.ArgumentParser, default_env: str = "hopper") -> None:
    p.add_argument("--env", default=None, help=f"environment (default {default_env}; hopper, halfcheetah, ant, "
                   f"humanoid, walker2d, door, point, ...)")
    p.set_defaults(default_env=default_env)
    p.add_argument("--steps", type=int, default=None, help="total environment steps (default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="root seed")
    p.add_argument("--num-envs", type=int, default=None, help="parallel environments")
    p.add_argument("--config", default=None, metavar="NAME|FILE",
                   help=f"a named config shipped in configs/ ({', '.join(named_configs())}; "
                        f"reference = the authors' setting in full) or a YAML file of overrides; "
                        f"default: the env's fast preset")
    p.add_argument("--cpu", action="store_true",
                   help="the CPU preset: settings affordable on a few CPU cores (tdil_jax.config.presets.CPU_PRESET); "
                        "the default for the MuJoCo tasks on a machine without an accelerator")
    p.add_argument("--gpu-preset", action="store_true",
                   help="keep the env's GPU-sized preset even on a machine without an accelerator")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one config field, e.g. --set batch_size=512 (repeatable)")
    p.add_argument("--out", default=None, help="run directory (default: runs/<env>-<algo>-seed<seed>)")
    add_time_limit_arg(p, "chunk")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def add_time_limit_arg(p: argparse.ArgumentParser, unit: str) -> None:
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help=f"end within this many seconds of the start, at a {unit} boundary (the next {unit} "
                        f"is timed as the longest so far; the first always runs): evaluated, "
                        f"checkpointed and summarised as at the end (--resume continues it)")


def time_limit(args) -> float | None:
    """--time-limit, checked: None or a positive number of seconds."""
    t = getattr(args, "time_limit", None)
    if t is not None and not (t > 0 and t != float("inf")):
        raise UsageError(f"--time-limit {t}: must be a positive number of seconds")
    return t


def wants_cpu_preset(args) -> bool:
    """Whether a run applies CPU_PRESET: --cpu, or by default on a machine without an accelerator
    for the MuJoCo tasks when no --config names a setting (`print_cpu_preset_note` says so);
    --gpu-preset keeps the GPU-sized preset."""
    if getattr(args, "cpu", False):
        if getattr(args, "gpu_preset", False):
            raise UsageError("--cpu and --gpu-preset contradict each other: pass one of them")
        return True
    if getattr(args, "gpu_preset", False) or args.config:
        return False
    import jax

    from tdil_jax.envs import PROBE_ENVS

    return jax.default_backend() == "cpu" and (args.env or args.default_env) not in PROBE_ENVS  # an MJX task


def print_cpu_preset_note(args, cfg) -> None:
    """The one line that says a run took the CPU preset by default (`wants_cpu_preset`); the
    commands print it once every check has passed, so a refused run's stderr stays one line."""
    from tdil_jax.run.cpu_note import preset_note

    line = preset_note(cfg, getattr(args, "cpu", False))
    if line:
        print(line, file=sys.stderr, flush=True)


def explicit_overrides(args, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The fields the command line sets itself (--config's YAML, --set, the named flags)."""
    overrides: dict[str, Any] = {}
    if args.config:
        overrides.update(load_yaml(resolve_config(args.config)[1]))
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE, e.g. --set batch_size=512")
        k, v = item.split("=", 1)
        overrides[k.strip()] = v.strip()
    for k, v in (extra or {}).items():
        if v is not None:
            overrides[k] = v
    for k, attr in (("total_env_steps", "steps"), ("seed", "seed"), ("num_envs", "num_envs")):
        if getattr(args, attr, None) is not None:
            overrides[k] = getattr(args, attr)
    return overrides


def config_from_args(args, extra: dict[str, Any] | None = None) -> Config:
    """The config a command line asks for (`configure` without the explicit fields)."""
    return configure(args, extra)[0]


def configure(args, extra: dict[str, Any] | None = None) -> tuple[Config, dict[str, Any]]:
    """(The config of the preset, --config, --set and `extra`; the fields the command line set
    itself, `explicit_overrides`)."""
    cpu = wants_cpu_preset(args)
    explicit = explicit_overrides(args, extra)
    overrides: dict[str, Any] = {}
    if cpu:
        overrides["preset"] = "cpu"
    if args.config:
        name, _ = resolve_config(args.config)
        overrides["preset"] = f"cpu+{name}" if cpu else name
    overrides.update(explicit)
    # TDIL+BC's CPU levers (presets.CPU_TDIL_BC) only where no --config names a setting of its own
    cfg = make_config(args.env or args.default_env, overrides, cpu=cpu, tdil_levers=cpu and not args.config)
    if args.num_envs is not None and "updates_per_env_step" not in overrides:
        # keep a whole number of updates per iteration when only num_envs changes
        import dataclasses
        g = cfg.updates_per_env_step * cfg.num_envs
        if abs(g - round(g)) > 1e-9 or round(g) < 1:
            cfg = dataclasses.replace(cfg, updates_per_env_step=1.0)
    return cfg, explicit


# flags that set the run's config: with --resume the run's own config.json rules instead
_CONFIG_FLAGS = ("env", "seed", "num_envs", "config", "cpu", "gpu_preset", "set", "out", "algo", "variant", "demo", "num_demos",
                 "alpha", "beta", "no_hard_negatives", "reward_path", "seeds", "sweep")


def refuse_config_flags_with_resume(args) -> None:
    """--resume continues a run with its saved config; a flag that would change it is refused
    (only --steps may raise the total)."""
    given = [f"--{name.replace('_', '-')}" for name in _CONFIG_FLAGS
             if getattr(args, name, None) not in (None, False, [])]
    if given:
        raise UsageError(f"--resume continues the run with its saved config; {', '.join(given)} would change "
                         f"it: drop {'it' if len(given) == 1 else 'them'} (only --steps may raise the total)")


def check_writable(out: Path) -> None:
    """Creates `out` and probes it; call it only after every other check has passed. On failure,
    the directories it created are removed again, so a refused run leaves nothing behind."""
    out = Path(out)
    created = [d for d in (out, *out.parents) if not d.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        for d in created:  # deepest first; only the (empty) directories made here
            try:
                d.rmdir()
            except OSError:
                pass
        raise UsageError(f"output directory {str(out)!r} cannot be written ({e.strerror}); "
                         f"pass --out with a writable path") from None


def main_guard(fn: Callable[[], int | None], debug: bool) -> int:
    """Runs `fn`, turning the product's own errors into one line on stderr and exit code 2; brax's
    maintenance notice is hidden unless `debug` (every CLI goes through here)."""
    if not debug:
        quiet_library_warnings()
    from tdil_jax.demos import DemoError
    from tdil_jax.envs import EnvUnavailableError, UnknownEnvError
    from tdil_jax.run.rundir import RunDirError

    try:
        return fn() or 0
    except (ConfigError, UnknownEnvError, EnvUnavailableError, DemoError, UsageError, RunDirError,
            FloatingPointError) as e:
        if debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def quiet_library_warnings() -> None:
    """Hides brax's maintenance notice, so a refused run's stderr is its one error line."""
    import warnings

    warnings.filterwarnings("ignore", message="Brax System", category=UserWarning)


def wants_debug(argv) -> bool:
    return "--debug" in (argv if argv is not None else sys.argv) or bool(os.environ.get("TDIL_DEBUG"))


@dataclasses.dataclass(frozen=True)
class TrainJob:
    """What `python -m tdil_jax.train` trains, from its arguments (`train_job`)."""
    cfg: Config
    out: Path
    seeds: Optional[int]              # None: one run (the single-run layout)
    sweep: Optional[tuple]            # (field, values) of --sweep
    env_and_demo: tuple
    resume: bool
    deadline_s: Optional[float]


def train_job(args, extra: dict) -> TrainJob:
    """The train command's arguments, checked, as a job: the config (from --resume's run
    directory, made by a resumable algorithm, or from the preset, --config, --set
    and `extra`), the runs (--seeds, --sweep), the run directory (writable), the demo (loaded
    and checked before anything is written or compiled); prints the one-line notes and the
    header. Every refusal is a one-line error (main_guard)."""
    from tdil_jax import demos
    from tdil_jax.run import cpu_note, sweep_spec
    from tdil_jax.run.results import format_value
    from tdil_jax.run.rundir import RunDir

    deadline_s = time_limit(args)   # a bad --time-limit is refused before anything is written
    if args.resume:
        refuse_config_flags_with_resume(args)
    elif args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: must be at least 1")
    if getattr(args, "distributed", False):
        import jax
        try:
            jax.distributed.initialize()  # before anything touches a device
        except (ValueError, RuntimeError) as e:
            raise UsageError(f"--distributed: jax.distributed.initialize() failed ({e}); launch "
                             f"under a cluster manager (see launch/slurm_sweep.sh) or drop --distributed") from None
    if not args.resume:
        cfg, explicit = configure(args, extra)
        seeds = args.seeds if args.seeds is not None or args.sweep is None else 1
        parsed = None if args.sweep is None else sweep_spec.parse_sweep(args.sweep)  # refuse before compiling
        kind = f"seed{cfg.seed}" if seeds is None else f"seeds{seeds}" + ("" if parsed is None else f"-{parsed[0]}")
        out = Path(args.out or f"runs/{cfg.env}-{cfg.method}-{kind}")
    else:   # the run's own config and program; no flag but --steps could change them (refused above)
        rd = RunDir(args.resume)
        cfg, (seeds, parsed), out = rd.config(args.steps, expect_algo=algorithms.resumable_methods()), rd.program(), rd.path
        explicit = {}
    if parsed is not None:
        cfg = sweep_spec.sweep_config(cfg, *parsed)
    runs = f"{cfg.total_env_steps:,} env steps"
    if seeds is not None:
        n = seeds * (1 if parsed is None else len(parsed[1]))
        values = "" if parsed is None else f" x {parsed[0]}=" + ",".join(format_value(v) for v in parsed[1])
        runs = f"{n} runs ({seeds} seeds{values}) in one program, {cfg.total_env_steps:,} env steps each"
    env_and_demo = demos.load_for(cfg)
    check_writable(out)
    cfg, before, after = cpu_note.notes(cfg, env_and_demo[1], asked_for_cpu=getattr(args, "cpu", False),
                                        explicit=explicit, resumed=bool(args.resume))
    path = f", reward path {cfg.reward_path}" if algorithms.get(cfg.algo).reward_path else ""
    header = f"tdil: {cfg.method} on {cfg.env} ({cfg.preset} config), {runs}, {cfg.num_envs} envs{path} -> {out}"
    print("\n".join([*before, header, *after]), file=sys.stderr, flush=True)
    return TrainJob(cfg, out, seeds, parsed, env_and_demo, bool(args.resume), deadline_s)
