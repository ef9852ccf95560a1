"""Expert trainers beside the SAC expert (`python -m tdil_jax.expert`): ARS V2-t, a linear
policy by random search (ars)."""
