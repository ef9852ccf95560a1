"""The product's SAC on MuJoCo's C physics: the backbone with only the physics layer swapped
(issue 44, point 1).

The same `tdil_jax.agent.sac.SAC` (networks, losses, optimisers, the config's textbook sizes of
bench/sac_backbone.py) learns on hopper stepped by MuJoCo's C physics (float64) of the MjModel
the MJX env simulates (float32). Observation, reward, reset noise, frame skip, the healthy test
and the episode's end mirror brax's hopper (brax/envs/hopper.py); at start the script steps both
from the same state with the same actions and records the largest observation and reward
difference. The host loop: S seeds side by side, one vmapped update per env step after 5,000
uniform warm-up steps, a numpy replay buffer; every `--eval-every` env steps 5 deterministic
episodes per seed in the C env, returns over the shipped demo's (3,130.5). Compare with
bench/results/sac_backbone/hopper_train+eval_uniform (the same SAC and settings on MJX).

    python bench/sac_c_physics.py --out runs/sac_c_hopper --seeds 3 --steps 150000 --time-limit 7000
    python bench/sac_c_physics.py --out runs/sac_c_hopper --resume --steps 150000

Writes OUT/metrics.jsonl (one row per seed and evaluation), OUT/result.json (card, commit,
command, the agreement check, the curves) and OUT/state.pkl (what --resume reads).
"""

from __future__ import annotations

import argparse
import json
import pickle
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos  # noqa: E402
from tdil_jax.agent.sac import SAC  # noqa: E402
from tdil_jax.config import hparams as hparams_lib, make_config  # noqa: E402
from tdil_jax.envs import make_env  # noqa: E402
from tdil_jax.envs.types import Transition  # noqa: E402

SETTINGS = dict(num_envs=1, updates_per_env_step=1.0, batch_size=256, hidden_sizes=(256, 256),
                warmup_steps=5000, warmup_actions="uniform", buffer_size=200_000,
                unhealthy_termination="train+eval", eval_episodes=5)


class CHopper:
    """brax's hopper (its defaults: n_frames 4, reset noise 5e-3, healthy z > 0.7, |angle| < 0.2,
    |q[2:], qd| < 100) on MuJoCo's C physics; `terminate` ends an episode at an unhealthy state."""

    def __init__(self, model, terminate: bool, n_frames: int = 4, noise: float = 5e-3):
        import mujoco
        self.mujoco, self.model, self.data = mujoco, model, mujoco.MjData(model)
        self.terminate, self.n_frames, self.noise = terminate, n_frames, noise
        self.dt = model.opt.timestep * n_frames

    def set_state(self, qpos, qvel):
        self.data.qpos[:], self.data.qvel[:] = qpos, qvel
        self.data.ctrl[:] = 0.0
        self.mujoco.mj_forward(self.model, self.data)
        return self.obs()

    def reset(self, rng: np.random.Generator):
        m = self.model
        return self.set_state(m.qpos0 + rng.uniform(-self.noise, self.noise, m.nq),
                              rng.uniform(-self.noise, self.noise, m.nv))

    def obs(self):
        pos = self.data.qpos.copy()
        pos[1] = self.data.xpos[1, 2]
        return np.concatenate([pos[1:], np.clip(self.data.qvel, -10, 10)]).astype(np.float32)

    def step(self, action):
        x0 = self.data.xpos[1, 0]
        self.data.ctrl[:] = action
        for _ in range(self.n_frames):
            self.mujoco.mj_step(self.model, self.data)
        d = self.data
        state = np.concatenate([d.qpos[2:], d.qvel])
        healthy = bool(np.all((state > -100) & (state < 100)) and d.xpos[1, 2] > 0.7 and -0.2 < d.qpos[2] < 0.2)
        healthy_reward = 1.0 if self.terminate else float(healthy)
        reward = (d.xpos[1, 0] - x0) / self.dt + healthy_reward - 1e-3 * float(np.sum(np.square(action)))
        return self.obs(), reward, self.terminate and not healthy


def agreement(model, steps: int = 20, seeds: int = 3) -> dict:
    """Our MJX env and CHopper from the same state, the same random actions: the largest |obs|
    and |reward| difference over `steps` steps (float32 against float64 physics)."""
    env = make_env("hopper", terminate=True)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    c = CHopper(model, terminate=True)
    worst_obs, worst_rew = 0.0, 0.0
    for s in range(seeds):
        st = reset(jax.random.PRNGKey(s))
        c.set_state(np.asarray(st.pipeline_state.q, np.float64), np.asarray(st.pipeline_state.qd, np.float64))
        worst_obs = max(worst_obs, float(np.max(np.abs(c.obs() - np.asarray(st.obs)))))
        rng = np.random.default_rng(s)
        for _ in range(steps):
            a = rng.uniform(-1, 1, 3).astype(np.float32)
            st = step(st, jnp.asarray(a))
            o, r, _ = c.step(a.astype(np.float64))
            worst_obs = max(worst_obs, float(np.max(np.abs(o - np.asarray(st.obs)))))
            worst_rew = max(worst_rew, abs(r - float(st.reward)))
    return {"steps": steps, "seeds": seeds, "max_abs_obs_diff": worst_obs, "max_abs_reward_diff": worst_rew}


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        return "unknown"


class Runner:
    """S seeds of SAC on CHopper: numpy buffer and envs, one vmapped jitted update per env step."""

    def __init__(self, cfg, seeds: list[int], model):
        self.cfg, self.seeds, S = cfg, seeds, len(seeds)
        self.sac = SAC(cfg, 11, 3)
        self.hp = hparams_lib.build(cfg, "sac")
        self.envs = [CHopper(model, terminate=True) for _ in seeds]
        self.eval_envs = [CHopper(model, terminate=True) for _ in seeds]
        self.update = jax.jit(jax.vmap(self.sac.update, in_axes=(0, 0, 0, None)))
        self.act = jax.jit(jax.vmap(self.sac.act))
        self.act_det = jax.jit(jax.vmap(self.sac.act_deterministic))
        n = cfg.buffer_size
        self.buf = {"obs": np.zeros((S, n, 11), np.float32), "action": np.zeros((S, n, 3), np.float32),
                    "reward": np.zeros((S, n), np.float32), "next_obs": np.zeros((S, n, 11), np.float32),
                    "terminated": np.zeros((S, n), bool)}
        self.size, self.ptr, self.env_steps = 0, 0, 0
        self.rng = np.random.default_rng(seeds[0] + 12345)
        self.key = jax.random.PRNGKey(seeds[0])
        keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
        self.state = jax.vmap(self.sac.init)(keys)
        self.obs = np.stack([e.reset(self.rng) for e in self.envs])
        self.t = np.zeros(S, int)
        self.last = {}

    def _keys(self):
        self.key, k = jax.random.split(self.key)
        return jax.random.split(k, len(self.seeds))

    def step(self):
        S, cfg = len(self.seeds), self.cfg
        if self.env_steps < cfg.warmup_steps:
            a = self.rng.uniform(-1, 1, (S, 3)).astype(np.float32)
        else:
            a = np.asarray(self.act(self.state.actor_params, jnp.asarray(self.obs), self._keys()))
        for i, e in enumerate(self.envs):
            o2, r, term = e.step(a[i].astype(np.float64))
            j = self.ptr
            self.buf["obs"][i, j], self.buf["action"][i, j], self.buf["reward"][i, j] = self.obs[i], a[i], r
            self.buf["next_obs"][i, j], self.buf["terminated"][i, j] = o2, term
            self.t[i] += 1
            if term or self.t[i] >= cfg.episode_length:
                o2, self.t[i] = e.reset(self.rng), 0
            self.obs[i] = o2
        self.ptr = (self.ptr + 1) % cfg.buffer_size
        self.size = min(self.size + 1, cfg.buffer_size)
        self.env_steps += 1
        if self.env_steps >= cfg.warmup_steps:
            idx = self.rng.integers(0, self.size, (S, cfg.batch_size))
            take = lambda x: jnp.asarray(np.take_along_axis(x, idx.reshape(idx.shape + (1,) * (x.ndim - 2)), 1))
            batch = Transition(obs=take(self.buf["obs"]), action=take(self.buf["action"]),
                               reward=take(self.buf["reward"]), next_obs=take(self.buf["next_obs"]),
                               terminated=take(self.buf["terminated"]),
                               truncated=jnp.zeros((S, cfg.batch_size), bool))
            self.state, self.last = self.update(self.state, batch, self._keys(), self.hp)

    def evaluate(self, episodes: int) -> np.ndarray:
        """[S] mean return of `episodes` deterministic episodes per seed (fixed reset seeds)."""
        S, out = len(self.seeds), np.zeros((len(self.seeds), episodes))
        for ep in range(episodes):
            rng = np.random.default_rng(10_000 + ep)
            obs = np.stack([e.reset(rng) for e in self.eval_envs])
            alive, ret = np.ones(S, bool), np.zeros(S)
            for _ in range(self.cfg.episode_length):
                a = np.asarray(self.act_det(self.state.actor_params, jnp.asarray(obs)))
                for i, e in enumerate(self.eval_envs):
                    if alive[i]:
                        obs[i], r, term = e.step(a[i].astype(np.float64))
                        ret[i] += r
                        alive[i] = not term
                if not alive.any():
                    break
            out[:, ep] = ret
        return out.mean(1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=150_000)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS")
    p.add_argument("--resume", action="store_true", help="continue from OUT/state.pkl")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from brax.io import mjcf
    from etils import epath
    model = mjcf.load(epath.resource_path("brax") / "envs/assets/hopper.xml").mj_model
    demo_return = float(np.mean(demos.load("hopper").episode_return))
    t0 = time.time()
    if a.resume:
        with open(out / "state.pkl", "rb") as f:
            saved = pickle.load(f)
        runner = Runner(make_config("hopper", saved["settings"]), saved["seeds"], model)
        for k in ("buf", "size", "ptr", "env_steps", "rng", "obs", "t"):
            setattr(runner, k, saved[k])
        runner.key, runner.state = jnp.asarray(saved["key"]), jax.tree.map(jnp.asarray, saved["state"])
        result = json.loads((out / "result.json").read_text())
        result["commands"].append(" ".join(sys.argv))
    else:
        settings = dict(SETTINGS, total_env_steps=a.steps, seed=a.seed)
        runner = Runner(make_config("hopper", settings), [a.seed + i for i in range(a.seeds)], model)
        result = {"card": "cpu: " + (subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
                                      + " cores"), "commit": commit(), "commands": [" ".join(sys.argv)],
                  "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()},
                  "seeds": runner.seeds, "demo_return": demo_return, "agreement": agreement(model),
                  "versions": {"jax": jax.__version__, "mujoco": __import__("mujoco").__version__}}
        (out / "metrics.jsonl").write_text("")
        print("agreement MJX vs C:", result["agreement"], flush=True)
    rate_t, rate_n = time.time(), runner.env_steps
    while runner.env_steps < a.steps:
        runner.step()
        if runner.env_steps % a.eval_every == 0:
            rets = runner.evaluate(runner.cfg.eval_episodes)
            m = {k: np.asarray(v) for k, v in runner.last.items()}
            with open(out / "metrics.jsonl", "a") as f:
                for i, s in enumerate(runner.seeds):
                    row = {"seed": s, "env_steps": runner.env_steps, "time_s": time.time() - t0,
                           "eval/return": float(rets[i]), "eval/normalized_return": float(rets[i] / demo_return),
                           **{k: float(v[i]) for k, v in m.items()}}
                    f.write(json.dumps(row) + "\n")
            rate = (runner.env_steps - rate_n) / (time.time() - rate_t)
            print(f"{runner.env_steps:,} env steps  {rate:.0f}/s  normalised "
                  + " ".join(f"{r / demo_return:.3f}" for r in rets), flush=True)
            if a.time_limit and time.time() - t0 > a.time_limit:
                break
    saved = {"settings": result["settings"], "seeds": runner.seeds, "key": np.asarray(runner.key),
             "state": jax.device_get(runner.state),
             **{k: getattr(runner, k) for k in ("buf", "size", "ptr", "env_steps", "rng", "obs", "t")}}
    tmp = out / "state.pkl.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(saved, f)
    tmp.replace(out / "state.pkl")
    result["env_steps"] = runner.env_steps
    (out / "result.json").write_text(json.dumps(result, indent=1))
    print(f"sac_c_physics: {runner.env_steps:,} env steps, {time.time() - t0:.0f} s -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
