# GPU-fast TDIL on hopper: many envs, the split first layer with bf16 hidden layers.
num_envs: 128
updates_per_env_step: 0.5
batch_size: 512
reward_path: split_bf16
