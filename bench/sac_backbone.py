"""The product's SAC on the true reward, R seeds in one vmapped program: the backbone every
reward learner sits on, measured against known-good SACs at equal env steps (issue 44).

Settings default to the textbook SAC of the C-physics hopper expert (`../shared/demos/hopper.json`:
2 x 256, batch 256, one env, one update per env step, 5,000 warm-up steps); `--set` changes
one field at a time; `--form` picks the task's form (`Config.unhealthy_termination`). The run
directory is the sweep layout (metrics.jsonl with one row per seed and evaluation, checkpoints,
learning_curve.png), so `--time-limit` and `--resume` work as for `tdil_jax.train`;
`eval/normalized_return` is the return over the shipped demo's.

    python bench/sac_backbone.py --env hopper --form train+eval --seeds 3 --steps 150000 \
        --out runs/sac_hopper_term --time-limit 7200
    python bench/sac_backbone.py --resume runs/sac_hopper_term --time-limit 3600
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos
from tdil_jax.run import loop  # noqa: E402
from tdil_jax.run.batching import make_batched, placer, seed_keys  # noqa: E402
from tdil_jax.config import Config, coerce, make_config  # noqa: E402
from tdil_jax.envs import env_kwargs  # noqa: E402
from tdil_jax.run.runs import Runs  # noqa: E402
from tdil_jax.agent.trainer import make_sac_trainer  # noqa: E402

# the C-physics expert's SAC (../shared/demos/hopper.json "expert_algo"), in Config's fields;
# warm-up actions come from the untrained policy (the product's), not uniform (that SAC's)
TEXTBOOK = dict(num_envs=1, updates_per_env_step=1.0, batch_size=256, hidden_sizes=(256, 256),
                warmup_steps=5000, buffer_size=1_000_000, chunk_env_steps=5000, eval_every=10_000,
                eval_episodes=5, checkpoint_every=10_000, eval_protocols=())


def build(cfg: Config, seeds: list[int]):
    trainer = make_sac_trainer(cfg)
    batched = make_batched(trainer, len(seeds))
    place = placer()
    return Runs(trainer, seeds, list(range(len(seeds))), [{} for _ in seeds],
                lambda: place(batched.init(seed_keys(seeds))), batched.prefill, batched.train_chunk,
                batched.evaluate, place)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="hopper")
    p.add_argument("--form", default="task", help="Config.unhealthy_termination: task | train | train+eval")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--steps", type=int, default=150_000)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", default=None)
    p.add_argument("--resume", default=None, metavar="RUN_DIR")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS")
    p.add_argument("--demo", default=None, help="the demo whose return normalises (default: the env's shipped one)")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.resume:
        out = Path(a.resume)
        saved = json.loads((out / "config.json").read_text())
        fields = {k: coerce(k, v) for k, v in saved["config"].items()}
        if a.steps != p.get_default("steps"):
            fields["total_env_steps"] = a.steps
        cfg, seeds = Config(**fields), [r["seed"] for r in saved["runs"]]
        demo_return = float(saved["demo_return"])
    else:
        over = dict(TEXTBOOK, total_env_steps=a.steps, seed=a.seed, unhealthy_termination=a.form)
        for item in a.set:
            k, _, v = item.partition("=")
            over[k] = v
        cfg = make_config(a.env, over)
        seeds = [a.seed + i for i in range(a.seeds)]
        out = Path(a.out or f"runs/sac-{a.env}-{a.form}-seeds{a.seeds}")
        demo_return = float(np.mean(demos.load(a.demo or cfg.env).episode_return))
    t0 = time.time()
    res = loop.run(None, out, runs=build(cfg, seeds), resume=bool(a.resume), quiet=a.quiet,
                   demo_return=demo_return, deadline_s=a.time_limit,
                   plot_keys=("eval/normalized_return", "alpha", "entropy"),
                   references={"eval/normalized_return": 1.0},
                   title=f"SAC on {cfg.env}'s reward ({a.form if not a.resume else cfg.unhealthy_termination}), "
                         f"{len(seeds)} seeds",
                   run_info={"algo": "sac-expert", "env_kwargs": env_kwargs(cfg.env), "demo_return": demo_return,
                             "seeds": len(seeds), "runs": [{"run": i, "seed": s} for i, s in enumerate(seeds)],
                             "command": " ".join(sys.argv)})
    print(f"sac_backbone: {int(np.asarray(res.state.env_steps)[0]):,} env steps, {time.time() - t0:.0f} s "
          f"this segment -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
