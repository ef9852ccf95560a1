"""Baselines on the same trainer as TDIL (same envs, SAC, buffer, evaluation, checkpoints and
one-program train_step), chosen with `Config.algo` / `--algo`:

  bc    behavioural cloning on the demo's (s, a) pairs (bc.py)
  gail  off-policy GAIL: a discriminator on (s, a), SAC on its reward (gail.py)
  pwil  primal Wasserstein imitation: an online greedy coupling to the demo (pwil.py)
"""
