"""Check the shipped demos as a user would (issue #16 item 2).

For each demo shipped in tdil_jax/demos and each of its episodes: the recorded return and
length, the return re-summed from the per-step rewards, and the whole episode re-simulated
open loop in this machine's MJX from the recorded initial simulator state with the recorded
actions: the re-simulated return, and how far the observations drift from the recorded
ones (max |diff| over the first 20 / 100 / all steps, the first step where it exceeds 1e-2).
Open loop on another device's float32 numerics, contact dynamics may drift: that measures
how reproducible the demo is, not whether it is valid. Writes OUT/shipped_demos.json and
OUT/shipped_demos.md.

    python bench/check_demos.py --out bench/results/shipped_demos
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos  # noqa: E402
from tdil_jax.envs import BatchedEnv, make_env  # noqa: E402
from tdil_jax.run.rundir import package_versions, xla_flags  # noqa: E402
from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.agent.rollout import replay  # noqa: E402


def check(name: str) -> dict:
    env = make_env(name)
    b = BatchedEnv(env, 1, 1000)
    d = demos.load(name, num_demos=3, obs_size=b.obs_size, action_size=b.action_size)
    collected = d.metadata.get("xla_flags")  # XLA's CPU threading changes the floats (results/shipped_demos/xla_threads)
    if collected is not None and collected != xla_flags():
        print(f"note: the {name} demo was collected with XLA_FLAGS={collected!r}, this replay runs with "
              f"{xla_flags()!r}; expect drift", file=sys.stderr)
    rows = []
    for i in range(d.num_episodes):
        e = d.episode(i)
        t0 = time.time()
        nxt, rew = jax.device_get(replay(env, e["init_qpos"], e["init_qvel"], e["action"], e["init_task"]))
        diff = np.max(np.abs(np.asarray(nxt) - e["next_obs"]), axis=-1)
        over = np.nonzero(diff > 1e-2)[0]
        rows.append({
            "episode": i, "length": int(e["reward"].shape[0]),
            "recorded_return": float(d.episode_return[i]), "resummed_return": float(e["reward"].sum()),
            "metadata_return": float(d.metadata["episode_returns"][i]),
            "resimulated_return": float(np.sum(rew)),
            "max_obs_diff_first_20": float(diff[:20].max()), "max_obs_diff_first_100": float(diff[:100].max()),
            "max_obs_diff_all": float(diff.max()),
            "first_step_diff_over_1e-2": None if over.size == 0 else int(over[0]),
            "terminated_steps": int(e["terminated"].sum()), "truncated_last": bool(e["truncated"][-1]),
            "replay_s_incl_compile": time.time() - t0})
        print(name, rows[-1], flush=True)
    return {"env": name, "obs_size": d.obs_size, "action_size": d.action_size,
            "made_by": d.metadata.get("expert_algo"), "expert_env_steps": d.metadata.get("expert_env_steps"),
            "expert_device": d.metadata.get("device"), "env_kwargs": d.metadata.get("env_kwargs"),
            "collected_xla_flags": collected, "episodes": rows}


def markdown(res: list[dict]) -> str:
    lines = ["| env | episode | length | recorded return | re-simulated return (open loop) | "
             "max obs drift, first 20 / 100 / all steps | first step drift > 1e-2 |",
             "|---|---|---|---|---|---|---|"]
    for r in res:
        for e in r["episodes"]:
            lines.append(f"| {r['env']} | {e['episode']} | {e['length']} | {e['recorded_return']:.1f} | "
                         f"{e['resimulated_return']:.1f} | {e['max_obs_diff_first_20']:.1e} / "
                         f"{e['max_obs_diff_first_100']:.1e} / {e['max_obs_diff_all']:.1e} | "
                         f"{e['first_step_diff_over_1e-2']} |")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    res = [check(n) for n in demos.shipped()]
    rec = {"card": f"{jax.devices()[0].device_kind} ({os.cpu_count()} cores)",
           "commit": os.environ.get("TDIL_COMMIT", "unknown"), "command": " ".join(sys.argv),
           "versions": package_versions(), "xla_flags": xla_flags(), "demos": res}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "shipped_demos.json", rec)
    (out / "shipped_demos.md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
