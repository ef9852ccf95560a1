"""The paper's main-table comparison on our trainer: BC / GAIL / PWIL / TDIL+BC / TDIL+IRL,
one demo, the same env steps and the same seeds for every method (issue #9).

Each method is one program of --seeds vmapped runs (`tdil_jax.run.sweep.run_sweep`); the table
gives mean ± std over seeds of the normalised return (return / demo return) of the final
policy and of the oracle-best one, as in the paper's Table 2 (blind selection for TDIL).

    python bench/baselines_table.py --env hopper --seeds 3 --steps 500000 --out $OUT
    python bench/baselines_table.py --env point --demo demo.npz --seeds 3 --steps 3000 --out /tmp/t
Writes OUT/baselines_<env>.json (card, commit, command, per-method results) and prints the
markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.config import make_config  # noqa: E402
from tdil_jax.demos import load_for  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.run.sweep import run_sweep  # noqa: E402

METHODS = {"BC": {"algo": "bc"}, "GAIL": {"algo": "gail"}, "PWIL": {"algo": "pwil"},
           "TDIL+BC": {"algo": "tdil", "variant": "tdil+bc"}, "TDIL+IRL": {"algo": "tdil", "variant": "tdil+irl"}}


def cell(ms) -> str:
    return "–" if ms["mean"] is None else f"{ms['mean']:.2f} ± {ms['std']:.2f}"


def normalized_table(title: str, first: str, entries: dict, wall: bool = False) -> list[str]:
    """Markdown lines: a row per entry (name -> results with final / oracle / blind
    normalised returns, and `wall_clock_s` when `wall`)."""
    extra = " wall s |" if wall else ""
    lines = [title, "", f"| {first} | final | oracle-best | blind-best |{extra}",
             "|---|---|---|---|" + ("---|" if wall else "")]
    for name, m in entries.items():
        lines.append(f"| {name} | {cell(m['final_normalized'])} | {cell(m['oracle_normalized'])} | "
                     f"{cell(m['blind_normalized'])} |" + (f" {m['wall_clock_s']:.0f} |" if wall else ""))
    return lines


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="hopper")
    p.add_argument("--demo", default="")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", required=True)
    p.add_argument("--runs-dir", default="/tmp/baseline_runs")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = dict(kv.split("=", 1) for kv in args.set)
    rec = {"card": jax.devices()[0].device_kind, "commit": os.environ.get("TDIL_COMMIT", "unknown"),
           "command": " ".join(sys.argv), "versions": package_versions(), "env": args.env,
           "seeds": args.seeds, "env_steps": args.steps, "methods": {}}
    env_and_demo = None
    for name in args.methods.split(","):
        cfg = make_config(args.env, {**overrides, **METHODS[name], "demo": args.demo,
                                     "total_env_steps": args.steps})
        env_and_demo = env_and_demo or load_for(cfg)
        t0 = time.time()
        res = run_sweep(cfg, Path(args.runs_dir) / name, seeds=args.seeds, quiet=True, env_and_demo=env_and_demo)
        entry = res["table"][0]
        rec["demo_return"] = res["demo_return"]
        rec["methods"][name] = {"config": cfg.to_dict(), "wall_clock_s": time.time() - t0,
                                "env_steps": res["env_steps"], "final_normalized": entry["final_normalized"],
                                "oracle_normalized": entry["oracle_normalized"],
                                "blind_normalized": entry["blind_normalized"]}
        write_json(out / f"baselines_{args.env}.json", rec)
    lines = normalized_table(f"{args.env}, 1 demo (return {rec['demo_return']:.1f}), {args.seeds} seeds, "
                             f"{args.steps:,} env steps; normalised return mean ± std", "method", rec["methods"])
    (out / f"baselines_{args.env}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
