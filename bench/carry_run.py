"""A run directory, small enough to commit, that the next machine resumes (issue 30).

    python bench/carry_run.py RUN DEST      # DEST: RUN without its replay buffer
    python -m tdil_jax.expert --resume DEST_COPY --time-limit S   # later, elsewhere
    python bench/carry_run.py RUN DEST --selected-only   # config, logs and selected models only

Development machines are wiped between sessions and a long CPU run (the ant expert) outlives
one. Its full checkpoint holds the replay buffer (tens of MB); this writes DEST with the same
config.json (``checkpoint_buffer`` set to false), metrics, selection and selected policies,
and one checkpoint of the newest step without the buffer. `--resume` of DEST restores the
networks, optimiser moments, temperature and step counts, and refills an empty buffer with a
warm-up from the restored policy (`Runs.restore`): the curve goes on from the same weights,
but it is not the exact resume that the full checkpoint gives. Any learner's run (an expert,
TDIL, a baseline): one run, or R runs of one program (`--seeds`/`--sweep`, `bench/sac_backbone.py`:
a checkpoint folder per run, run{i}/checkpoints); a TDIL run's discriminators, their targets and
the BC optimiser travel with the networks, its amortised reward labels (in the buffer) do not.
Each selected model (best_*/) is carried at the newest step a resume from DEST needs.
`--selected-only` leaves the train state out: DEST is not resumable, but `python -m
tdil_jax.evaluate DEST --which oracle` and the report read it (about 2 MB for 3 SAC runs).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import jax

from tdil_jax.run.rundir import RunDir
from tdil_jax.io.checkpoint import Checkpointer
from tdil_jax.io import write_json
from tdil_jax.run.runs import saved_state

SKIP = {"checkpoints", "tb", "policies"}   # rewritten (checkpoints), not needed (tb), pruned (policies)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("dest")
    p.add_argument("--keep-policies", type=int, default=1, help="newest evaluation policies to keep")
    p.add_argument("--selected-only", action="store_true",
                   help="no train state and no evaluation policies: evaluable, not resumable")
    a = p.parse_args(argv)
    run, dest = Path(a.run), Path(a.dest)
    if dest.exists():
        sys.exit(f"carry_run: {dest} exists; remove it or choose another DEST")
    rd = RunDir(run)
    saved, cfg = rd.saved(), rd.config()
    step, states = None, {}
    if not a.selected_only:   # the train state, without its buffer
        step, states = _newest_states(run, saved, cfg)

    tmp = dest.with_name(dest.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in run.iterdir():
        if f.name in SKIP or (f.is_dir() and f.name.startswith("run") and (f / "checkpoints").is_dir()):
            continue
        if f.is_dir() and f.name.startswith("best_"):   # the newest selected model at or before `step`
            kept = sorted(int(d.name) for d in f.iterdir() if d.name.isdigit() and (step is None or int(d.name) <= step))
            if kept:
                shutil.copytree(f / str(kept[-1]), tmp / f.name / str(kept[-1]))
            continue
        (shutil.copytree if f.is_dir() else shutil.copy2)(f, tmp / f.name)
    pols = sorted((run / "policies").iterdir(), key=lambda d: int(d.name)) if (run / "policies").is_dir() else []
    for d in pols[-a.keep_policies:] if a.keep_policies > 0 and not a.selected_only else []:
        shutil.copytree(d, tmp / "policies" / d.name)
    saved["config"]["checkpoint_buffer"] = False
    step = step if step is not None else max((int(r["env_steps"]) for r in rd.metrics() if "env_steps" in r), default=0)
    saved["carried_from"] = {"run": str(run), "step": int(step),
                             "note": "selected models only (bench/carry_run.py --selected-only): evaluate "
                                     "and report read it, --resume cannot" if a.selected_only else
                                     "checkpoint without the replay buffer (bench/carry_run.py): a "
                                     "--resume refills the buffer with a warm-up from the restored policy"}
    write_json(tmp / "config.json", saved)
    for rel, (step, state) in ({} if a.selected_only else states).items():
        light = Checkpointer(tmp / rel, keep=None)
        light.save(step, state.replace(buffer=None))
        light.close()
    tmp.rename(dest)
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    print(f"carry_run: {dest} (step {step}, {size / 1e6:.1f} MB, no replay buffer)")
    return 0


def _newest_states(run: Path, saved: dict, cfg):
    """(step, {checkpoint folder: full state}) of a run, the same newest step in each folder."""
    trainer = _trainer(saved, cfg)
    abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed))
    folders = [Path("checkpoints")] if (run / "checkpoints").is_dir() else sorted(
        (d.relative_to(run) for d in run.glob("run*/checkpoints")), key=lambda d: int(d.parent.name[3:]))
    states = {}
    for rel in folders:   # each folder holds one run's full state
        full = Checkpointer(run / rel, keep=None)
        step = full.latest_step()
        states[rel] = (step, full.restore(step, saved_state(cfg, abstract)))
        full.close()
    if len({st for st, _ in states.values()}) != 1:
        sys.exit(f"carry_run: the runs of {run} hold different newest steps "
                 f"({ {str(k): v[0] for k, v in states.items()} }); resume it until they agree")
    return next(iter(states.values()))[0], states


def _trainer(saved: dict, cfg):
    """The trainer whose state the run's checkpoints hold (its shapes only are used)."""
    if saved.get("algo") == "sac-expert":
        from tdil_jax.agent.trainer import make_sac_trainer

        return make_sac_trainer(cfg)
    from tdil_jax.config import algorithms
    from tdil_jax.demos import load_for

    env, demo = load_for(cfg)   # the demo sizes the discriminators' inputs and the BC batch
    return algorithms.make_trainer(cfg, demo, env)


if __name__ == "__main__":
    sys.exit(main())
