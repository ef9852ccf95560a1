"""The paper's motivating grid world (§3, Fig. 1-2) in pure JAX: env, discrete SAC, figures."""
