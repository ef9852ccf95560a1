"""The algorithm and its networks: actor, critics and discriminator (networks), the replay
buffer, SAC's losses and steps, TDIL's levers beyond the paper, the discriminator's training,
R_TDIL / R_IRL, rollouts, the trainer, and TDIL's one-program train_step (tdil)."""
