"""A run directory, for one run or R runs of one program: `RunDir` is the only code that reads
or writes its config.json, its end-of-run report.json, its checkpoints and its selected models
(the train, evaluate, expert, expert_ars and report commands all go through it).

  config.json         the config, the package versions and what the command recorded (the
                      algorithm, the demo's return; R runs: `runs`, `seeds`, `sweep`); written once
  report.json         the end-of-run report (tdil_jax.run.results.report): each run's selected
                      models' returns and the table over seeds; directories from before it hold
                      summary.json (one run) or results.json (R runs), read as reports
  checkpoints/, policies/, best_*/, selection*.json   the saved state (tdil_jax.run.saved)
  metrics.jsonl / .csv, tb/, learning_curve.png       the logs (tdil_jax.io.logger, io.plots)
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp

from tdil_jax.io import write_json
from tdil_jax.io.checkpoint import Checkpointer
from tdil_jax.io.logger import read_jsonl
from tdil_jax.run import results
from tdil_jax.run.saved import Checkpoints, RunDirError, Selection

__all__ = ["RunDir", "RunDirError", "package_versions", "xla_flags", "version_changes"]

FORMAT_VERSION = 1
# What a checkpoint's structure depends on besides tdil_jax itself (the train state holds MJX
# data, whose fields change between mujoco-mjx releases): recorded in config.json
VERSIONED = ("jax", "jaxlib", "flax", "optax", "mujoco", "mujoco-mjx", "brax", "orbax-checkpoint")


def package_versions() -> dict[str, str]:
    """The installed versions of Python and of the packages a run's numbers and checkpoints depend on."""
    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def xla_flags() -> str:
    """The XLA_FLAGS this process runs under: XLA's CPU threading flags change MJX's float
    results, so a demo replays open loop exactly only under the flags it was collected with."""
    return os.environ.get("XLA_FLAGS", "")


def version_changes(saved: Optional[dict]) -> str:
    """'mujoco-mjx 4.1.0 -> 4.2.0, ...' between the versions a run recorded and the installed ones."""
    if not saved:
        return "its config.json does not record the package versions it was written with"
    now = package_versions()
    diff = [f"{k} {saved[k]} -> {now.get(k, 'not installed')}" for k in VERSIONED
            if k in saved and saved[k] != now.get(k)]
    return ("written with " + ", ".join(diff)) if diff else "written with the installed package versions"


class RunDir:
    """The run directory at `path` (see the module's docstring for its layout)."""

    CONFIG, REPORT = "config.json", "report.json"
    OLD_REPORTS = ("results.json", "summary.json")   # before report.json: R runs, one run

    def __init__(self, path):
        self.path = Path(path)
        self._saved: Optional[dict] = None

    def __str__(self) -> str:
        return str(self.path)

    # -- config.json ---------------------------------------------------------------------------
    def holds_run(self, state: bool = True) -> bool:
        """Whether a run was started here: config.json and its checkpoints (`state`), or at least
        its selected models (a directory carried for evaluation only, bench/carry_run.py)."""
        kept = ("checkpoints", "run*/checkpoints") + (() if state else ("best_*",))
        return (self.path / self.CONFIG).is_file() and any(d.is_dir() for g in kept for d in self.path.glob(g))

    def saved(self, flag: str = "--resume", kind: str = "a run directory", state: bool = True) -> dict:
        """config.json, parsed (a RunDirError that names `flag` when it is missing or unreadable);
        `state`: the directory must hold the checkpoints a resume needs."""
        if not self.holds_run(state):
            raise RunDirError(f"{flag} {str(self.path)!r}: not {kind} (no config.json and "
                              f"checkpoints/); pass the --out of an earlier run")
        return self._config_json(flag)

    def _config_json(self, flag: str = "--resume") -> dict:
        if self._saved is None:
            try:
                saved = json.loads((self.path / self.CONFIG).read_text())
                dict(saved["config"])
            except (OSError, ValueError, KeyError, TypeError):
                raise RunDirError(f"{flag} {str(self.path)!r}: config.json is missing or unreadable; the run "
                                  f"cannot be used") from None
            self._saved = saved
        return self._saved

    def write_config(self, config: dict, **info) -> None:
        """config.json of a new run: `config` (Config.to_dict), the package versions, `info`."""
        self.path.mkdir(parents=True, exist_ok=True)
        self._saved = {"format_version": FORMAT_VERSION, "config": config, "versions": package_versions(), **info}
        write_json(self.path / self.CONFIG, self._saved)

    @property
    def algo(self) -> Optional[str]:
        """What made the run: the recorded method (tdil+bc, bc, sac-expert, ars-expert, ...)."""
        return self._config_json().get("algo")

    @property
    def runs(self) -> Optional[list]:
        """The program's runs (their id `run`, `seed`, swept `value`); None for a single run."""
        return self._config_json().get("runs")

    def config(self, steps: Optional[int] = None, expect_algo=None, flag: str = "--resume", state: bool = True):
        """The run's Config from config.json (`steps` raises the total); `expect_algo`: the
        recorded methods the caller accepts; `state`: as for `saved`."""
        from tdil_jax.config import ConfigError, make_config

        saved = self.saved(flag, state=state)
        if expect_algo is not None and saved.get("algo") not in expect_algo:
            raise RunDirError(f"{flag} {str(self.path)!r}: made by {saved.get('algo')!r}, not by this command")
        values = dict(saved["config"])
        if steps is not None:
            values["total_env_steps"] = steps
        try:
            return make_config(values.pop("env"), values)
        except ConfigError as e:
            raise RunDirError(f"{flag} {str(self.path)!r}: its config no longer validates ({e})") from None

    def program(self) -> tuple[Optional[int], Optional[tuple]]:
        """(seeds, (field, values) or None) of a --seeds/--sweep program; (None, None) for one run."""
        saved = self._config_json()
        if "runs" not in saved:
            return None, None
        sweep = saved.get("sweep")
        seeds = int(saved.get("seeds") or len(saved["runs"]))
        if sweep is None:
            return seeds, None
        return seeds, (sweep["field"], [tuple(v) if isinstance(v, list) else v for v in sweep["values"]])

    def run_position(self, run: Optional[int]) -> Optional[int]:
        """Where run id `run` sits along the program's run axis (None for a single run)."""
        runs = self.runs
        if runs is None:
            if run is not None:
                raise RunDirError(f"--run {run}: {str(self.path)!r} holds a single run; drop --run")
            return None
        ids = [r["run"] for r in runs]
        if run is None or run not in ids:
            got = "" if run is None else f"--run {run}: no such run; "
            raise RunDirError(f"{got}{str(self.path)!r} holds the runs {ids[0]}..{ids[-1]} of a --seeds/--sweep "
                              f"program; choose one with --run I (the `seed` of its metrics rows)")
        return ids.index(run)

    def run_config(self, cfg, run: Optional[int]):
        """The config of run `run` of a program (its seed and swept value); `cfg` for a single run."""
        if run is None or self.runs is None:
            return cfg
        entry = next((r for r in self.runs if r["run"] == run), None)
        if entry is None:
            return cfg  # run_position names the problem
        change = {"seed": entry["seed"]}
        sweep = self._config_json().get("sweep")
        if sweep is not None:
            v = entry["value"]
            change[sweep["field"]] = tuple(v) if isinstance(v, list) else v
        return dataclasses.replace(cfg, **change)

    def written_with(self) -> str:
        """How the recorded package versions differ from the installed ones."""
        try:
            saved = json.loads((self.path / self.CONFIG).read_text()).get("versions")
        except (OSError, ValueError, AttributeError):
            saved = None
        return version_changes(saved)

    # -- the saved state -------------------------------------------------------------------------
    def checkpoints(self, runs, resume: bool) -> Checkpoints:
        """The runs' full-state checkpoints (refused when a new run would overwrite some)."""
        return Checkpoints(self.path, runs, resume, self.written_with)

    def checkpointer(self, keep: int = 2) -> Checkpointer:
        """checkpoints/ of a run that keeps its own state (the ARS expert)."""
        return Checkpointer(self.path / "checkpoints", keep=keep)

    def selection(self, runs, state, resumed_at: Optional[int] = None) -> Selection:
        return Selection(self.path, runs, state, resumed_at=resumed_at)

    def selected(self, which: str, like, run: Optional[int] = None):
        """(params, env step) of the `which` model (oracle | blind | last) shaped as `like`; in a
        program's directory, that of run `run` (its id)."""
        if which not in results.KINDS:
            raise RunDirError(f"--which {which!r}: choose one of {', '.join(('last', 'oracle', 'blind'))}")
        pos = self.run_position(run)
        ckpt = Checkpointer(self.path / f"best_{which}", keep=1)
        try:
            step = ckpt.latest_step()
            if step is None:
                raise RunDirError(f"no '{which}' policy under {str(self.path)!r} (the run has not evaluated yet)")
            if pos is None:
                return ckpt.restore(step, like), step
            n = len(self.runs)   # a program keeps every run's model stacked, with the step each was selected at
            like = jax.tree_util.tree_map(lambda x: jnp.zeros((n, *x.shape), x.dtype), like)
            got = ckpt.restore(step, {**like, "env_steps": jnp.zeros(n, jnp.int32)})
        finally:
            ckpt.close()
        step = int(got.pop("env_steps")[pos])
        if step < 0:
            raise RunDirError(f"no '{which}' policy for run {run} under {str(self.path)!r} (it has not been "
                              f"selected yet)")
        return jax.tree_util.tree_map(lambda x: x[pos], got), step

    def metrics(self) -> list[dict]:
        """metrics.jsonl's rows ([] before the first)."""
        f = self.path / "metrics.jsonl"
        return read_jsonl(f) if f.is_file() else []

    def elapsed_at(self, steps: int, key: str = "env_steps") -> float:
        """time_s of the last metrics row at or before `steps` (of `key`): the training time of
        the earlier segments a resume goes on from; 0 without one."""
        rows = [r for r in self.metrics() if r.get(key, steps + 1) <= steps]
        return float(rows[-1].get("time_s", 0.0)) if rows else 0.0

    # -- report.json -----------------------------------------------------------------------------
    def write_report(self, report: dict) -> None:
        write_json(self.path / self.REPORT, report)

    def has_report(self) -> bool:
        return any((self.path / f).is_file() for f in (self.REPORT, *self.OLD_REPORTS))

    def report(self) -> dict:
        """The end-of-run report; an older directory's results.json (the same layout) or
        summary.json (one run: converted) read as one. A RunDirError when there is none."""
        for name in (self.REPORT, *self.OLD_REPORTS):
            f = self.path / name
            if f.is_file():
                try:
                    got = json.loads(f.read_text())
                except ValueError:
                    raise RunDirError(f"{str(f)!r} is unreadable; re-run or --resume the run to rewrite it") from None
                return got if name != "summary.json" else _from_summary(got)
        raise RunDirError(f"{str(self.path)!r} holds no report (report.json) yet: the run has not finished a "
                          f"segment; --resume it")


def _from_summary(s: dict) -> dict:
    """An old single run's summary.json as a report: its one run's entry and the table."""
    entry = {"run": None, "seed": s.get("config", {}).get("seed"), "value": None}
    for new, old in (("final", "last"), ("oracle", "oracle"), ("blind", "blind")):
        for part in ("return", "normalized", "env_steps", "success_rate"):
            if f"{old}_{part}" in s:
                entry[f"{new}_{part}"] = s[f"{old}_{part}"]
    if "final_eval_return" in s:   # an expert's summary
        entry.update(final_return=s["final_eval_return"], oracle_return=s.get("best_eval_return"),
                     oracle_env_steps=s.get("best_env_steps"))
    if "blind_decrease_ratio" in s:
        entry["blind_decrease_ratio"] = s["blind_decrease_ratio"]
    if s.get("robust"):
        entry["robust"] = {n: {k.replace("last_", "final_"): v for k, v in r.items()} for n, r in s["robust"].items()}
    info = {k: v for k, v in s.items() if k in ("env", "algo", "variant", "demo_return", "env_steps", "wall_clock_s",
                                                 "device", "preset", "config", "iterations")}
    table = results.summarize([entry], None)
    return {"report_version": 0, "converted_from": "summary.json", **info, "seeds": 1, "sweep_field": None,
            "num_runs": 1, "runs": [entry], "table": table, "table_text": results.format_table(table, None)}
