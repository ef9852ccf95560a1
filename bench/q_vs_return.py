"""Is the critic right? The learned soft Q(s_t, a_t) of a TDIL+BC checkpoint against the soft
Monte Carlo return of R_TDIL that its own policy collects from s_t (issue 44, the layer above).

From a run's full checkpoint at `--step`: the policy samples episodes on the training env's
form, each step's R_TDIL comes from that checkpoint's D_hat (Eq. 7, as training relabels), and

    G_t = r_t + sum_{k>=1} gamma^k (r_{t+k} - alpha log pi(a_{t+k} | s_{t+k}))

is what SAC's critic is trained to predict for (s_t, a_t) (its soft Bellman target). G_t is
taken for t < T - H only (H = 500: the missing tail is at most gamma^H = 0.7 % of a value), so
Q - G is the critic's error on the states its policy now visits, not on the buffer's. Beside
it, the same critic on the demo's (s, a) against the demo's discounted R_TDIL; and, where the
checkpoint holds its buffer (`checkpoint_buffer=true`), the policy's log pi on the buffer's
states, whose -alpha log pi enters the critic's target there.

    python bench/q_vs_return.py RUN_DIR --step 25000 --episodes 4 --out q_vs_return.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tdil_jax import demos  # noqa: E402
from tdil_jax.agent.networks import sample_action  # noqa: E402
from tdil_jax.agent.tdil import TDIL, make_tdil_trainer  # noqa: E402
from tdil_jax.envs import train_terminate  # noqa: E402
from tdil_jax.io.checkpoint import Checkpointer  # noqa: E402
from tdil_jax.run.rundir import RunDir  # noqa: E402
from tdil_jax.run.runs import saved_state  # noqa: E402

HORIZON = 500


def soft_returns(r, logp, alpha: float, gamma: float) -> np.ndarray:
    """G_t = r_t + sum_{k>=1} gamma^k (r_{t+k} - alpha logp_{t+k}) for every t of one episode
    (alpha = 0: the plain discounted return)."""
    g = np.zeros(len(r))
    acc = 0.0                             # the soft return from t + 1 on
    for i in range(len(r) - 1, -1, -1):
        g[i] = r[i] + gamma * acc
        acc = r[i] - alpha * logp[i] + gamma * acc
    return g


class Probe:
    """What one run of the directory needs, built (and compiled) once for all its checkpoints."""

    def __init__(self, rd: RunDir, run: int, episodes: int):
        cfg = self.cfg = rd.run_config(rd.config(flag="q_vs_return", state=True), run)
        _, self.demo = demos.load_for(cfg)
        trainer = make_tdil_trainer(cfg, self.demo)
        self.run, self.episodes, self.length, self.sac = run, episodes, cfg.episode_length, trainer.sac
        self.like = saved_state(cfg, jax.eval_shape(trainer.init, jax.random.PRNGKey(cfg.seed)))
        self.ck = Checkpointer(Path(rd.path) / f"run{run}" / "checkpoints", keep=None)
        self.tdil = TDIL(cfg, self.demo.obs.shape[-1], self.demo.action.shape[-1])
        if self.tdil.use_gail:
            raise SystemExit("q_vs_return: the run mixes a GAIL reward (beta > 0); only R_TDIL is rebuilt here")
        sac, renv, length = trainer.sac, trainer.env, cfg.episode_length

        def episode(actor_params, critic_params, key):
            k_reset, k_run = jax.random.split(key)

            def body(carry, k):
                es, alive = carry
                mean, log_std = sac.actor.apply(actor_params, es.obs)
                a, logp = sample_action(mean, log_std, k)
                q = jnp.min(sac.critic.apply(critic_params, es.obs, a), -1)
                nxt = renv.step(es, a)
                return (nxt, alive * (1.0 - nxt.done)), (nxt.obs, logp, q, alive)

            _, out = jax.lax.scan(body, (renv.reset(k_reset), jnp.float32(1.0)), jax.random.split(k_run, length))
            return out

        self.rollout = jax.jit(jax.vmap(episode, in_axes=(None, None, 0)))
        self.reward = jax.jit(lambda t, hp, x: self.tdil.tdil_reward(t, x, hp))

    def buffer_logp(self, state, rows: int = 20000) -> dict:
        """The policy's log pi on the replay buffer's states (the soft target's next states),
        over `rows` evenly spaced rows: all, the warm-up's, the newest 10,000 (an unwrapped
        buffer of a full checkpoint only; {} otherwise)."""
        n, buf = int(state.buffer.size), state.buffer
        if n == 0 or int(buf.insert_pos) != n % buf.capacity:
            return {}
        idx = np.linspace(0, n - 1, min(n, rows)).astype(int)
        mean, log_std = self.sac.actor.apply(state.sac.actor_params, buf.data.obs[idx])
        _, logp = sample_action(mean, log_std, jax.random.PRNGKey(2000 + self.run))
        logp, warm = np.asarray(logp), self.cfg.warmup_iterations * self.cfg.num_envs
        return {"rows": n, "logp_mean": float(logp.mean()),
                "logp_warmup_rows": float(logp[idx < warm].mean()) if (idx < warm).any() else None,
                "logp_newest_10k": float(logp[idx >= n - 10000].mean())}

    def restore(self, step: int):
        if step not in self.ck.all_steps():
            raise SystemExit(f"q_vs_return: no checkpoint at step {step} under {self.ck.directory} (it has "
                             f"{self.ck.all_steps()}); pass one of those to --step")
        try:
            return self.ck.restore(step, self.like)
        except ValueError:   # a run from before q_start_entropy joined the hparams (its value there: 0)
            hp0 = {k: v for k, v in self.like.hparams.items() if k != "q_start_entropy"}
            state = self.ck.restore(step, self.like.replace(hparams=hp0))
            return state.replace(hparams={**state.hparams, "q_start_entropy": jnp.float32(0.0)})


def measure(probe: Probe, step: int) -> dict:
    cfg, demo, length = probe.cfg, probe.demo, probe.length
    state = probe.restore(step)
    t, hp = state.extra, state.hparams
    a, gamma = float(jnp.exp(state.sac.log_alpha)), float(cfg.gamma)
    next_obs, logp, q, alive = probe.rollout(state.sac.actor_params, state.sac.critic_params,
                                             jax.random.split(jax.random.PRNGKey(1000 + probe.run), probe.episodes))
    r = np.asarray(probe.reward(t, hp, next_obs.reshape(-1, next_obs.shape[-1]))).reshape(q.shape)
    logp, q, alive = (np.asarray(x) for x in (logp, q, alive))
    rows = []
    for e in range(probe.episodes):
        g = soft_returns(r[e], logp[e], a, gamma)
        n = max(1, length - HORIZON)
        live = alive[e, :n] > 0
        rows.append({"q_mean": float(q[e, :n][live].mean()), "g_mean": float(g[:n][live].mean()),
                     "reward_per_step": float(r[e].mean()), "steps_alive": int(alive[e].sum()),
                     "logp_mean": float(logp[e][alive[e] > 0].mean()),
                     "q_first": float(q[e, 0]), "g_first": float(g[0])})
    # the same critic on the demo's own pairs: Q(s_e, a_e) against the demo's discounted R_TDIL
    q_demo = np.asarray(jnp.min(probe.sac.critic.apply(state.sac.critic_params, jnp.asarray(demo.obs),
                                                        jnp.asarray(demo.action)), -1))
    r_demo = np.asarray(probe.reward(t, hp, jnp.asarray(demo.next_obs)))
    g_demo = soft_returns(r_demo, np.zeros_like(r_demo), 0.0, gamma)
    n_demo = max(1, len(r_demo) - HORIZON)
    out = {"run": probe.run, "seed": cfg.seed, "step": step, "alpha": a, "gamma": gamma,
            "demo": {"q_mean": float(q_demo[:n_demo].mean()), "g_mean": float(g_demo[:n_demo].mean()),
                     "reward_per_step": float(r_demo.mean())},
            "terminating": bool(train_terminate(cfg)), "episodes": rows,
            "q_mean": float(np.mean([x["q_mean"] for x in rows])),
            "g_mean": float(np.mean([x["g_mean"] for x in rows])),
            "reward_per_step": float(np.mean([x["reward_per_step"] for x in rows])),
            # the soft target's entropy term per step on the visited states: -alpha log pi
            "entropy_term_per_step": -a * float(np.mean([x["logp_mean"] for x in rows]))}
    buffer_logp = probe.buffer_logp(state)
    if buffer_logp:
        out["buffer"] = {**buffer_logp, "entropy_term_per_step": -a * buffer_logp["logp_mean"]}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--step", type=int, action="append", default=None,
                   help="checkpoint step (repeatable; default: run 0's newest)")
    p.add_argument("--run", type=int, action="append", default=None, help="run index (default: all)")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    rd = RunDir(a.run_dir)
    runs = a.run if a.run is not None else [r["run"] for r in rd.runs]
    probes = {i: Probe(rd, i, a.episodes) for i in runs}
    steps = a.step or [probes[runs[0]].ck.latest_step()]
    out = {"run_dir": str(rd.path), "horizon_cut": HORIZON, "command": " ".join(sys.argv), "results": []}
    for step in steps:
        for i in runs:
            res = measure(probes[i], step)
            out["results"].append(res)
            print(f"step {step} run {i}: Q(s,a) {res['q_mean']:.0f}, soft MC return {res['g_mean']:.0f}, "
                  f"R_TDIL per step {res['reward_per_step']:.1f}, alpha {res['alpha']:.3g}, "
                  f"-alpha log pi per step {res['entropy_term_per_step']:.1f}; on the demo: "
                  f"Q {res['demo']['q_mean']:.0f}, return {res['demo']['g_mean']:.0f}"
                  + (f"; log pi on the buffer's states {res['buffer']['logp_mean']:.1f}" if "buffer" in res else ""),
                  flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
