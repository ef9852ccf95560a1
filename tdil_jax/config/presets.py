"""The settings a run starts from: per-environment presets and the CPU preset (`--cpu`),
each a dict of the Config fields that differ from the dataclass defaults."""

from __future__ import annotations

from typing import Any

# Per-environment presets (fields that differ from the dataclass defaults).
# GPU-sized: many environments in parallel, several updates per iteration.
_GPU = dict(num_envs=128, updates_per_env_step=0.5, batch_size=512, chunk_env_steps=25_600,
            eval_every=51_200, warmup_steps=8192)
# Robust evaluation beside the nominal one (tdil_jax.envs.protocols): 20 random first actions, and
# 10x the reset noise of hopper / walker2d (brax's scale 5e-3; 5x for humanoid's 1e-2, 5x for
# halfcheetah's and ant's 0.1)
_ROBUST = ("random_start:20", "reset_noise:0.05")
PRESETS: dict[str, dict[str, Any]] = {
    "hopper": dict(_GPU, total_env_steps=2_000_000, eval_protocols=_ROBUST),
    "walker2d": dict(_GPU, total_env_steps=3_000_000, eval_protocols=_ROBUST),
    "halfcheetah": dict(_GPU, total_env_steps=3_000_000, eval_protocols=("random_start:20", "reset_noise:0.5")),
    "ant": dict(_GPU, total_env_steps=3_000_000, eval_protocols=("random_start:20", "reset_noise:0.5")),
    "humanoid": dict(_GPU, total_env_steps=5_000_000, eval_protocols=_ROBUST),
    # AdroitHandDoor-v1 as the paper runs it: 200-step episodes, up to 1M steps, evaluation
    # episodes that start with five random-action steps (success rate beside the return);
    # robust: 20 random first steps (the door has no reset-noise scale)
    "door": dict(_GPU, total_env_steps=1_000_000, episode_length=200, eval_random_steps=5,
                 eval_protocols=("random_start:20",)),
    # cheap environments for tests and demos of the code path
    "point": dict(episode_length=50, total_env_steps=20_000, chunk_env_steps=1000, eval_every=5000,
                  warmup_steps=500, hidden_sizes=(64, 64), disc_hidden_sizes=(64, 64),
                  batch_size=64, buffer_size=50_000, eval_episodes=4, checkpoint_every=5000),
}


# Settings affordable on a CPU of a few cores (`--cpu`, issue #22), applied over the env's
# preset: the SAC backbone at the textbook sizes of issue 44 (docs/BACKBONE.md), shared by every
# learner so that TDIL+BC and its baselines are compared on one backbone. Each field's reason is
# beside it; the measured curves: bench/results/hopper_long/, halfcheetah_long/, sac_backbone/.
CPU_PRESET: dict[str, Any] = dict(
    total_env_steps=200_000,
    num_envs=1,                      # as the reference: one env, one update per env step
    updates_per_env_step=1.0,        # as the reference
    batch_size=256,                  # as the reference (issue 44: batch 64 and 4 envs slowed SAC on hopper)
    hidden_sizes=(256, 256),         # ref. 3x256: the shipped demos' experts used 2x256; half the SAC cost
    disc_hidden_sizes=(128, 128),    # ref. 3x256: one 128x128 matmul per (s', s_e) pair, ~8x cheaper reward
    reward_path="split_bf16",        # bf16 hidden matmuls: 2x fp32 on an avx512_bf16 CPU, within 2 % of faithful;
                                     # the train CLI measures split against it and keeps the faster (cpu_note)
    relabel_every=10_000,            # amortised R_TDIL: stored at insert; buffer + demo relabelled every 10k env steps
    buffer_size=200_000,             # ref. 1e6: the run's length, so nothing is dropped either way
    warmup_steps=5000,               # ref. 2000: the C-physics experts' SAC's 5,000 ...
    warmup_actions="uniform",        # ... uniform random actions (docs/BACKBONE.md: ahead of the policy's warm-up)
    chunk_env_steps=5000, eval_every=10_000, eval_episodes=5, checkpoint_every=20_000,
)

# TDIL+BC's levers on the CPU preset (issue 44, point 3: together ahead of BC at equal steps and
# seeds on hopper to 185k and halfcheetah to 100k, bench/results/hopper_long/ and halfcheetah_long/,
# not on walker2d; none of them is the paper's, `--config reference` has none). Applied by
# `make_config(..., cpu=True)` to --algo tdil --variant tdil+bc only, and not under a named
# --config; every field can be set back with --set.
CPU_TDIL_BC: dict[str, Any] = dict(
    q_start=10_000,                  # a BC warm start: SAC's actor loss and alpha enter after 10k updates
    q_norm=2.5,                      # the actor's Q term scaled to 2.5 / mean|Q| (TD3+BC's lambda), so BC is not swamped
    critic_layer_norm=True,          # LayerNorm critics (RLPD): Q stays bounded off the data
    actor_states="expert",           # the actor's SAC loss on the demo batch's states, where the critic saw the demo
)
