import jax
import jax.numpy as jnp
import numpy as np

from tdil_jax.agent import buffer
from tdil_jax.envs.types import Transition


def batch(start, n):
    x = jnp.arange(start, start + n, dtype=jnp.float32)
    return Transition(obs=x[:, None], action=x[:, None], reward=x, next_obs=x[:, None] + 0.5,
                      terminated=x % 2 == 0, truncated=x % 3 == 0)


def test_insert_wraps_around_fifo():
    b = buffer.init(5, 1, 1, 1)
    b = buffer.insert(b, batch(0, 3))
    assert int(b.size) == 3 and int(b.insert_pos) == 3
    b = buffer.insert(b, batch(3, 4))  # writes 3,4 then wraps: 5 -> slot 0, 6 -> slot 1
    assert int(b.size) == 5 and int(b.insert_pos) == 2
    np.testing.assert_array_equal(b.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(b.data.next_obs[:, 0], [5.5, 6.5, 2.5, 3.5, 4.5])
    np.testing.assert_array_equal(b.data.terminated, [False, True, True, False, True])


def test_sample_only_from_filled_part():
    b = buffer.insert(buffer.init(100, 1, 1, 7), batch(10, 7))
    s = jax.jit(buffer.sample, static_argnums=2)(b, jax.random.PRNGKey(0), 4000)
    vals = set(np.asarray(s.reward).tolist())
    assert vals == set(range(10, 17))  # every filled slot is hit, no empty slot ever
    np.testing.assert_array_equal(s.next_obs[:, 0], s.reward + 0.5)  # rows stay aligned
