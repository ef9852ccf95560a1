# The authors' setting in full (paper Sec. 5 and the reference code; docs/FIDELITY.md):
# one environment, one update per environment step, batch 256, a 2000-step warm-up, the
# critic Polyak rate 1e-4, the env's done flag ignored in bootstrapping, 3M environment
# steps, evaluation every 5000 steps (the code: every 5 episodes of 1000 steps), the
# faithful per-batch reward. Everything else is the dataclass default (buffer
# 1e6, 3 x 256 networks, learning rates 3e-4, alpha 0.99, D_hat rate 1e-4).
num_envs: 1
updates_per_env_step: 1.0
batch_size: 256
warmup_steps: 2000
tau: 0.0001
# done ignored: the target bootstraps through terminations (y = r + gamma * Q', never
# r alone). Only ant and humanoid terminate at all (hopper / walker2d: no unhealthy
# termination); truncations are bootstrapped in every setting.
bootstrap_terminal: true
total_env_steps: 3000000
chunk_env_steps: 1000
eval_every: 5000
reward_path: faithful
relabel_every: 0
