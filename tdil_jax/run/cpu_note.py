"""What a CPU user is told before the first chunk: how long the configured run would take here.

The estimate is the cost model of docs/DESIGN.md, priced on this machine: the FLOPs of one gradient update
(SAC's critic, expert-critic, actor and BC steps, the D step on 3B pairs, and R_TDIL for
2 batches x N expert states, or per inserted transition plus the periodic whole-buffer
relabel when `relabel_every` > 0) divided by rates measured here in about a second: a
jitted forward+backward of an MLP of the run's sizes, and the run's reward path on a block
of (s', s_e) pairs. Physics and compile are left out (both small next to the learning on
the locomotion tasks at these sizes; for the envs in PHYSICS_BOUND, whose physics dominates,
the note says that instead); the progress bar's ETA, measured chunk by chunk, is the real one.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Optional

import jax
import jax.numpy as jnp

from tdil_jax.config import algorithms
from tdil_jax.config import Config, make_config

# the `--cpu` short look: past the CPU preset's BC warm start (TDIL+BC's Q term enters at 15k env
# steps), priced in the note by the same cost model (at the older batch-64, 4-env preset it took
# 14 min on 2 shared cores: bench/results/hopper_cpu/short_look.json)
SHORT_LOOK_STEPS = 30_000


def mlp_flops(d_in: int, hidden, d_out: int) -> int:
    sizes = [d_in, *hidden, d_out]
    return sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:]))


def pair_flops(cfg: Config, obs_size: int) -> int:
    """FLOPs of D on one (s', s_e) pair on the run's reward path (split: first layer shared)."""
    full = mlp_flops(2 * obs_size, cfg.disc_hidden_sizes, 1)
    if cfg.reward_path == "faithful":
        return full
    return full - 2 * 2 * obs_size * cfg.disc_hidden_sizes[0]


def update_costs(cfg: Config, obs_size: int, action_size: int, n_expert: int) -> dict:
    """Per gradient update: MLP FLOPs (forward+backward counted as 3x forward) of SAC's steps
    plus what the run's algorithm adds (`Algorithm.update_cost`: TDIL's D, expert critic and
    BC steps), and reward pairs (D on (s', s_e) pairs), averaged over the run."""
    B, H = cfg.batch_size, cfg.hidden_sizes
    fa = mlp_flops(obs_size, H, 2 * action_size)
    fc = 2 * mlp_flops(obs_size + action_size, H, 1)          # twin critic
    critic = B * (3 * fc + fa + fc)                             # grads of Q, next action, target Q
    actor = B * (3 * fa + 3 * fc)
    extra_mlp, pairs = algorithms.get(cfg.algo).update_cost(cfg, obs_size, action_size, n_expert, mlp_flops)
    return {"mlp_flops": float(critic + actor + extra_mlp), "reward_pairs": float(pairs)}


def _median_s(fn, reps: int = 3) -> float:
    jax.block_until_ready(fn())
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return sorted(ts)[len(ts) // 2]


def measured_rates(cfg: Config, obs_size: int, expert_next_obs) -> dict:
    """MLP FLOP/s (forward+backward at the run's batch and sizes) and reward pairs/s here."""
    from tdil_jax.agent import rewards
    from tdil_jax.agent.networks import MLP, PairDiscriminator

    net = MLP(tuple(cfg.hidden_sizes), 1)
    x = jax.random.normal(jax.random.PRNGKey(0), (cfg.batch_size, obs_size))
    p = net.init(jax.random.PRNGKey(1), x)
    grad = jax.grad(lambda p, x: jnp.sum(net.apply(p, x) ** 2))
    steps = 32  # chained gradient steps in one program, as a training chunk runs them

    @jax.jit
    def chain(p, x):
        def body(p, _):
            return jax.tree_util.tree_map(lambda w, g: w - 1e-6 * g, p, grad(p, x)), None
        return jax.lax.scan(body, p, None, length=steps)[0]

    flops = steps * 3 * cfg.batch_size * mlp_flops(obs_size, cfg.hidden_sizes, 1)
    mlp_rate = flops / _median_s(lambda: chain(p, x))
    disc = PairDiscriminator(tuple(cfg.disc_hidden_sizes))
    e = jnp.asarray(expert_next_obs)
    dp = disc.init(jax.random.PRNGKey(2), e[:1], e[:1])
    rows = 128
    xs = e[jnp.arange(rows) % e.shape[0]] + 0.01
    r = jax.jit(lambda p, x, e: rewards.tdil_reward(disc.apply, p, x, e, cfg.reward_path))
    pair_rate = rows * e.shape[0] / _median_s(lambda: r(dp, xs, e))
    return {"mlp_flops_per_s": mlp_rate, "pairs_per_s": pair_rate}


def estimate_seconds(cfg: Config, obs_size: int, action_size: int, n_expert: int, rates: dict) -> float:
    """Wall clock of the run's updates on this machine by the cost model (physics, compile excluded)."""
    c = update_costs(cfg, obs_size, action_size, n_expert)
    per_update = c["mlp_flops"] / rates["mlp_flops_per_s"] + c["reward_pairs"] / rates["pairs_per_s"]
    return per_update * cfg.total_updates


def fmt_duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.0f} days"


# envs whose MJX physics, not the learning, sets the cost on a CPU: the note says so instead
# of pricing the learning (the cost model leaves physics out)
PHYSICS_BOUND = {"door": "3-7 env-steps/s for 1-16 envs on the 2-core development CPU, "
                         "bench/results/door_cpu; docs/DOOR.md"}


def is_mjx_task(env: str) -> bool:
    from tdil_jax.envs import PROBE_ENVS

    return env not in PROBE_ENVS


def cpu_note(cfg: Config, obs_size: int, action_size: int, expert_next_obs, *, cpu_preset: bool = False,
             backend: str | None = None, resumed: bool = False) -> str | None:
    """The one-line CPU note, or None on an accelerator or for the cheap test envs. `resumed`: the
    estimate is of the whole run, of which the resume does what is left, and the note says so."""
    if (backend or jax.default_backend()) != "cpu" or not is_mjx_task(cfg.env):
        return None
    if cfg.env in PHYSICS_BOUND:
        return (f"note: no GPU here, this is a CPU run: {cfg.env}'s MJX physics alone is slow on a CPU "
                f"({PHYSICS_BOUND[cfg.env]}), so {cfg.total_env_steps:,} env steps are a GPU's work. "
                f"Carrying on.")
    n = int(expert_next_obs.shape[0]) if algorithms.get(cfg.algo).reward_path else 0   # pairs through D
    rates = measured_rates(cfg, obs_size, expert_next_obs if n else jnp.zeros((1, obs_size)))
    est = estimate_seconds(cfg, obs_size, action_size, n, rates)
    what = "the --cpu preset" if cpu_preset else "these settings"
    if resumed:
        return (f"note: no GPU here, this is a CPU run: the whole run of {cfg.total_env_steps:,} env steps at {what} "
                f"takes about {fmt_duration(est)} on this machine from its start (the updates' cost model: physics and "
                f"compile excluded), and this resume does what is left; the progress bar's ETA is measured. Carrying on.")
    look = f"python -m tdil_jax.train --env {cfg.env} --cpu --steps {SHORT_LOOK_STEPS}"
    look_cfg = make_config(cfg.env, {"algo": cfg.algo, "total_env_steps": SHORT_LOOK_STEPS}, cpu=True)
    look_s = estimate_seconds(look_cfg, obs_size, action_size, n, rates)
    return (f"note: no GPU here, this is a CPU run: {cfg.total_env_steps:,} env steps at {what} would take "
            f"about {fmt_duration(est)} on this machine (the updates' cost model: physics and compile excluded; "
            f"at num_envs=1 a hopper run took 2.4x it on the 2-core development CPU; the progress bar's ETA "
            f"is measured); for a short look (about {fmt_duration(look_s)} by the same model): {look}. Carrying on.")


def faster_reward_path(cfg: Config, obs_size: int, expert_next_obs, margin: float = 1.1) -> tuple[str, dict]:
    """`split_bf16` where its bf16 hidden matmuls beat fp32 `split` on this CPU by `margin`
    (CPUs with avx512_bf16 / AMX: about 2x), else `split` (exact to fp32 rounding; on CPUs
    without native bf16 it is emulated and no faster: on the development CPU, AVX-512 without
    avx512_bf16, 0.21 vs 0.19-0.24 M pairs/s). Returns (path, pairs/s per path), measured here
    in about a second each."""
    import dataclasses

    rates = {p: measured_rates(dataclasses.replace(cfg, reward_path=p), obs_size, expert_next_obs)["pairs_per_s"]
             for p in ("split", "split_bf16")}
    return ("split_bf16" if rates["split_bf16"] >= margin * rates["split"] else "split"), rates


def preset_note(cfg: Config, asked_for_cpu: bool) -> Optional[str]:
    """The line that says a run took the CPU preset by default (not asked for with --cpu)."""
    if not cfg.preset.startswith("cpu") or asked_for_cpu:
        return None
    return (f"note: no GPU here, so {cfg.env} runs the --cpu preset (tdil_jax.config.presets.CPU_PRESET, sized for a "
            f"few CPU cores); pass --gpu-preset to run the GPU-sized preset anyway")


def choose_reward_path(cfg: Config, demo, explicit: dict) -> tuple[Config, Optional[str]]:
    """Under the CPU preset, TDIL's reward path measured on the spot: split_bf16 only where this
    CPU's bf16 matmuls are faster (`faster_reward_path`), unless the command line chose one;
    returns the config and the line that says which and why."""
    if not cfg.preset.startswith("cpu") or not algorithms.get(cfg.algo).reward_path or "reward_path" in explicit:
        return cfg, None
    path, rates = faster_reward_path(cfg, demo.obs_size, demo.next_obs)
    return dataclasses.replace(cfg, reward_path=path), (
        f"note: reward path {path} (measured here: split {rates['split'] / 1e6:.2f}, split_bf16 "
        f"{rates['split_bf16'] / 1e6:.2f} M pairs/s; bf16 is used only where it is >= 10 % faster); "
        f"--reward-path sets it")


def notes(cfg: Config, demo, *, asked_for_cpu: bool, explicit: dict, resumed: bool) -> tuple[Config, list, list]:
    """What a train command tells a CPU user, before and after its header line, and the config
    with the reward path chosen here: (cfg, lines before, lines after). A new run: the preset
    note and the reward path; every run on a machine without an accelerator: the cost note."""
    before = []
    if not resumed:
        preset = preset_note(cfg, asked_for_cpu)
        cfg, path_line = choose_reward_path(cfg, demo, explicit)
        before = [x for x in (preset, path_line) if x]
    note = cpu_note(cfg, demo.obs_size, demo.action_size, demo.next_obs, cpu_preset=cfg.preset.startswith("cpu"),
                    resumed=resumed)
    return cfg, before, [note] if note else []
