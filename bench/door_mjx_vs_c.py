"""The Adroit door: our MJX env against MuJoCo's C physics, with and without contacts (issue #21).

Our MJX env (float32) and MuJoCo's C physics (float64) on the same modified model, the C side
through Gymnasium-Robotics' own step code, from the same start and actions for 20 steps: the
largest |obs| and |reward| difference at each step, and the contacts the C run had, for
--seeds action seeds in two regimes: `free` (fingers near the open pose, arm and wrist
anywhere, arm slide held back: no contact) and `contact` (arm slide pushed to the door,
fingers random). Against sensitivity: the same C run again from a start whose joint
velocities are perturbed by 1e-6 rad/s (float32 rounding of the state is ~1e-7); where MJX
drifts and this does not, the drift is MJX's. Compiled with the tests' fast XLA options. Step cost: bench/perf.py
--only physics --physics-envs door.

    python bench/door_mjx_vs_c.py --out /tmp/door
Writes OUT/door_mjx_vs_c.json (card, commit, command, figures).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax.io import write_json  # noqa: E402
from tdil_jax.envs import make_env  # noqa: E402
from tdil_jax.envs import door as door_lib  # noqa: E402
from tdil_jax.run.rundir import package_versions  # noqa: E402

FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def agreement(env, seeds: int) -> dict:
    import mujoco
    from gymnasium_robotics.envs.adroit_hand.adroit_door import AdroitHandDoorEnv

    key = jax.random.PRNGKey(0)
    reset = jax.jit(env.reset).lower(key).compile(FAST_COMPILE)
    step = jax.jit(env.step).lower(reset(key), jnp.zeros((env.action_size,))).compile(FAST_COMPILE)
    model = door_lib.door_model()[0]
    lo, hi = model.actuator_ctrlrange.T
    open_hand = np.clip(-(lo + hi) / (hi - lo), -1, 1)
    forearm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "forearm")
    gtype = lambda g: mujoco.mjtGeom(model.geom_type[g]).name[len("mjGEOM_"):].lower()
    out = {}
    for regime in ("free", "contact"):
        runs = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            if regime == "free":
                a = np.clip(open_hand + rng.uniform(-0.15, 0.15, (20, 28)), -1, 1)
                a[:, 1:6] = rng.uniform(-1, 1, (20, 5))
                a[:, 0] = rng.uniform(-1, 0, 20)
            else:
                a = rng.uniform(-1, 1, (20, 28))
                a[:, 0] = 1.0
            a = a.astype(np.float32)
            state = reset(jax.random.PRNGKey(3 + seed))
            door_pos = np.asarray(state.info["door_pos"], np.float64)
            g, g2 = (AdroitHandDoorEnv() for _ in range(2))
            for env_c, dv in ((g, 0.0), (g2, 1e-6)):
                env_c.model, env_c.data = model, mujoco.MjData(model)
                env_c.reset(seed=0)
                env_c.set_env_state(dict(qpos=np.zeros(model.nq), qvel=np.full(model.nv, dv),
                                         door_body_pos=door_pos))
            obs_err, rew_err, c_err, contacts = [], [], [], {}
            for act in a:
                state = step(state, jnp.asarray(act))
                obs, reward, *_ = g.step(act.astype(np.float64))
                c_err.append(float(np.abs(g2.step(act.astype(np.float64))[0] - obs).max()))
                obs_err.append(float(np.abs(np.asarray(state.obs) - obs).max()))
                rew_err.append(abs(float(state.reward) - reward))
                for c in g.data.contact[:g.data.ncon]:
                    hand = [model.body_rootid[model.geom_bodyid[x]] == forearm for x in c.geom]
                    kind = ("hand-hand" if all(hand) else "hand-world" if any(hand) else "world-world")
                    name = f"{kind} {'-'.join(sorted(gtype(x) for x in c.geom))}"
                    contacts[name] = contacts.get(name, 0) + 1
            runs.append({"seed": seed, "max_obs_err_per_step": [float(f"{e:.2e}") for e in obs_err],
                         "c_vs_perturbed_c_per_step": [float(f"{e:.2e}") for e in c_err],
                         "max_reward_err": float(f"{max(rew_err):.2e}"), "contacts_c": contacts})
        out[regime] = {"runs": runs, "max_obs_err": max(max(r["max_obs_err_per_step"]) for r in runs),
                       "max_c_vs_perturbed_c": max(max(r["c_vs_perturbed_c_per_step"]) for r in runs),
                       "max_obs_err_runs_without_contact": max(
                           [max(r["max_obs_err_per_step"]) for r in runs if not r["contacts_c"]], default=None)}
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, default=8)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_env("door")
    rec = {"card": f"{jax.devices()[0].device_kind} ({os.cpu_count()} cores)",
           "commit": os.environ.get("TDIL_COMMIT", "unknown"), "command": " ".join(sys.argv),
           "load_average_at_start": list(os.getloadavg()), "versions": package_versions()}
    rec["agreement"] = agreement(env, args.seeds)
    rec["load_average_at_end"] = list(os.getloadavg())
    write_json(out / "door_mjx_vs_c.json", rec)
    print(out / "door_mjx_vs_c.json")


if __name__ == "__main__":
    main()
