"""No random key is consumed twice in any compiled function of any learner (issue 19).

The product keeps raw uint32 keys in its state (checkpoint format); here the trainers are
traced with typed keys (`jax.random.key`) under `jax.debug_key_reuse(True)`, whose static
check of the jaxpr raises KeyReuseError when one key feeds two draws (e.g. the agent and
expert indices of the GAIL step drawn from one key: correlated batches). Tracing only
(`jax.eval_shape`): nothing is compiled."""

import jax
import pytest

from tdil_jax import demos
from tdil_jax.config.algorithms import make_trainer
from tdil_jax.agent.trainer import make_sac_trainer

from conftest import tiny_tdil

LEARNERS = {"tdil+bc": dict(variant="tdil+bc"), "tdil+irl": dict(variant="tdil+irl"),
            "amortised": dict(variant="tdil+irl", relabel_every=2),
            "bc": dict(algo="bc"), "gail": dict(algo="gail"), "pwil": dict(algo="pwil"), "sac": None}


@pytest.mark.parametrize("name", list(LEARNERS))
def test_no_key_is_used_twice(name, point_demo_path):
    small = dict(updates_per_env_step=0.5, chunk_env_steps=8, eval_every=8)
    kw = LEARNERS[name]
    if kw is None:
        tr = make_sac_trainer(tiny_tdil(**small))
    else:
        demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
        tr = make_trainer(tiny_tdil(**small, **kw), demo)
    with jax.debug_key_reuse(True):
        state = jax.eval_shape(tr.init, jax.random.key(0))
        assert jax.dtypes.issubdtype(state.key.dtype, jax.dtypes.prng_key)  # the check is live
        state = jax.eval_shape(tr.prefill, state)
        jax.eval_shape(tr.train_chunk, state)
        jax.eval_shape(tr.evaluate, state, jax.random.key(1))
