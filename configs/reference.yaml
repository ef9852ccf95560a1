# The authors' reference settings (SPEC §6-7): one environment, one update per env step,
# batch 256, the unusual critic Polyak rate 1e-4, the faithful per-batch reward.
num_envs: 1
updates_per_env_step: 1.0
batch_size: 256
chunk_env_steps: 1000
eval_every: 10000
warmup_steps: 2000
tau: 0.0001
reward_path: faithful
bootstrap_terminal: true
