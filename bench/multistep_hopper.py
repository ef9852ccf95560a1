"""Multi-step expert proximity on MJX (issue 20, docs/MULTISTEP.md): tdil+bc with the k set
{1, 2, 4} against one-step tdil+bc, the same seeds, env steps and settings otherwise.

The k set is static (it sets D's output heads), so the two are two programs, one after the
other, each with its seeds batched in one program (`tdil_jax.run.sweep.run_sweep`). Writes
OUT/multistep_<env>.json (card, commit, command, versions, per-program config, results table
and learning curves) and prints a markdown table of normalised returns (mean ± std over seeds).

    python bench/multistep_hopper.py --out $OUT --seeds 3 --steps 1000000          # the GPU run
    python bench/multistep_hopper.py --env point --demo demo.npz --steps 600 --seeds 2 \\
        --set num_envs=4 --set batch_size=32 --set chunk_env_steps=200 --set eval_every=200 \\
        --set warmup_steps=128 --set hidden_sizes=32,32 --set disc_hidden_sizes=32,32 \\
        --set episode_length=20 --out /tmp/ms                                            # CPU dry run
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.run.cli import main_guard  # noqa: E402
from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.sweep import run_sweep  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baselines_table import normalized_table  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="hopper")
    p.add_argument("--demo", default="")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--ks", default="1,2,4", help="the multi-step k set compared with k = 1")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", required=True)
    p.add_argument("--runs-dir", default="/tmp/multistep_runs")
    args = p.parse_args()
    return main_guard(lambda: run(args), debug=False)


def run(args) -> int:
    overrides = dict(kv.split("=", 1) for kv in args.set)
    programs = {"k=1 (one-step TDIL)": {}, f"k in {{{args.ks}}}": {"multistep_ks": args.ks}}
    cfgs = {name: make_config(args.env, {**overrides, **extra, "algo": "tdil", "variant": "tdil+bc",
                                         "demo": args.demo, "total_env_steps": args.steps})
            for name, extra in programs.items()}          # every config validated before any run
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rec = {"card": jax.devices()[0].device_kind, "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions(), "env": args.env,
           "seeds": args.seeds, "env_steps": args.steps, "programs": {}}
    env_and_demo = None
    for i, (name, cfg) in enumerate(cfgs.items()):
        env_and_demo = env_and_demo or load_for(cfg)
        t0 = time.time()
        res = run_sweep(cfg, Path(args.runs_dir) / f"program{i}", seeds=args.seeds, quiet=True,
                        env_and_demo=env_and_demo)
        entry = res["table"][0]
        rec["demo_return"] = res["demo_return"]
        rec["programs"][name] = {"config": cfg.to_dict(), "wall_clock_s": time.time() - t0,
                                 "compile_s": res["compile_s"], "env_steps": res["env_steps"],
                                 "final_normalized": entry["final_normalized"],
                                 "oracle_normalized": entry["oracle_normalized"],
                                 "blind_normalized": entry["blind_normalized"], "runs": res["runs"]}
        write_json(out / f"multistep_{args.env}.json", rec)
    lines = normalized_table(f"{args.env} tdil+bc, 1 demo (return {rec['demo_return']:.1f}), {args.seeds} seeds, "
                             f"{args.steps:,} env steps; normalised return mean ± std", "k set", rec["programs"],
                             wall=True)
    (out / f"multistep_{args.env}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
