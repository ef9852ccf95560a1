"""Ship a run's candidate demo as tdil_jax/demos/ant.{npz,json} with its provenance.

The one-off script that wrote tdil_jax/demos/ant.json (run from the repository root as
`python bench/results/cpu_ant_ars/ship_demo.py RUN COLLECT_COMMAND` on a copy of the state now in fork_true_fine_1750;
the `xla_flags: ""` field was added afterwards, in 78456c6)."""
import json, shutil, sys
run, collect_cmd = sys.argv[1], sys.argv[2]
meta = json.load(open(f"{run}/demo_ant.json"))
rows = [json.loads(l) for l in open(f"{run}/metrics.jsonl")]
best = -1e9; log = []
for r in rows:
    if "eval/return" in r:
        best = max(best, r["eval/return"])
        log.append({"iteration": int(r["iteration"]), "env_steps": int(r["env_steps"]), "t": round(r["time_s"], 1),
                    "eval_return": round(r["eval/return"], 1), "best": round(best, 1)})
assert abs(best - meta["expert_eval_return"]) < 1e-3, (best, meta["expert_eval_return"])
b = max((r for r in rows if "eval/return" in r), key=lambda r: r["eval/return"])
last = int(rows[-1]["iteration"])
meta["expert_algo"] = ("ARS V2-t linear policy (tdil_jax.expert_ars: 60 antithetic direction pairs, top 20, "
    "running state normalisation) trained on the MJX env (MJX on the CPU); training episodes shaped "
    "(action cost 0.05 to iteration 850, then the task's own 0.5), evaluation and best selection on the task's "
    "own reward; the best-evaluated policy's deterministic episodes collected in the same MJX env")
meta["expert_best_iteration"] = int(b["iteration"])
meta["expert_env_steps"] = int(b["env_steps"])
meta["expert_wall_clock_s"] = round(b["time_s"], 1)
meta["device"] = ("cpu (2 cores, AMD EPYC with avx512_bf16, the development machine; from iteration 679 on "
                  "one XLA thread beside another ARS run)")
meta["expert_commands"] = [
    "python -m tdil_jax.expert_ars --env ant --set reward_shift=0 --set train_ctrl_cost=0.05 --out CTRL005 "
    "--time-limit 4500 --quiet --collect 3  (commit e1800f9; iterations 0 -> 400)",
    "python -m tdil_jax.expert_ars --resume CTRL005 [--iterations 3000] --time-limit S --quiet --collect 3  "
    "(commits a8bbec2, 45a4e86, 585bd8f; 400 -> 562 -> 679 -> 850)",
    "python -m tdil_jax.expert_ars --fork CTRL005 --out FINE --set train_ctrl_cost=-1 --set step_size=0.0075 "
    "--set noise=0.0125 --iterations 3000 --time-limit 6900 --quiet --collect 3  (commit a3f5038; 850 -> 1386)",
    f"python -m tdil_jax.expert_ars --resume FINE --iterations 3000 --time-limit 8400 --quiet --collect 3  "
    f"(commit a2159d7; 1386 -> {last})",
    collect_cmd,
]
meta["expert_wall_clock_note"] = (
    f"time_s of the best-evaluated iteration ({int(b['iteration'])}), summed over the lineage's segments "
    "(ctrl005 0-850, then its fork fork_true_fine); run directories with checkpoints in "
    "bench/results/cpu_ant_ars (ctrl005, fork_true_fine)")
meta["training_log"] = log
shutil.copyfile(f"{run}/demo_ant.npz", "tdil_jax/demos/ant.npz")
with open("tdil_jax/demos/ant.json", "w") as f:
    json.dump(meta, f, indent=1)
    f.write("\n")
print("shipped", meta["episode_returns"], "best", best, "at", int(b["iteration"]))
