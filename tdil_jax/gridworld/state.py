"""What a grid-world run carries: the demonstration on device, the discriminators' and the
whole run's state (one pytree, vmappable over methods and seeds), the trainer's functions,
and the compact form in which the replay buffer stores grid transitions."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.gridworld.config import AgentConfig
from tdil_jax.gridworld.env import GridState, GridWorld
from tdil_jax.gridworld.layout import NUM_ACTIONS
from tdil_jax.agent.sac import SACState
from tdil_jax.envs.types import Transition


@struct.dataclass
class Expert:
    """The demonstration on device (N transitions, padded to the horizon)."""

    obs: jax.Array          # [N, d]
    action: jax.Array       # [N, 4] one-hot
    action_index: jax.Array  # [N] int32
    next_obs: jax.Array     # [N, d]  s^e_1..s^e_N: the R_TDIL reference set
    next_cell: jax.Array    # [N] int32


@struct.dataclass
class DiscState:
    td_params: Any
    td_target_params: Any
    td_opt_state: Any
    gail_params: Any
    gail_opt_state: Any
    ms_params: Any = None           # multi-step D^(k) (multistep_ks), its target and optimiser
    ms_target_params: Any = None
    ms_opt_state: Any = None


@struct.dataclass
class GridTrainState:
    """Everything a run carries: one pytree, vmappable over methods and seeds."""

    sac: SACState
    disc: DiscState
    buffer: buffer_lib.BufferState
    env_state: GridState
    key: jax.Array           # typed PRNG key, the training stream
    step: jax.Array          # int32 train_steps done
    hparams: dict            # float32 scalars: method weights and coefficients


class GridTrainer(NamedTuple):
    """Static pieces and jitted functions of one (layout, agent config)."""

    env: GridWorld
    agent_cfg: AgentConfig
    expert: Expert
    l2_map: jax.Array        # [C] R_L2 of arriving in each cell
    init: Callable           # (key, hparams) -> GridTrainState
    prefill: Callable        # state -> state
    train_chunk: Callable    # state -> (state, metrics [chunk])
    policy_probs: Callable   # actor_params -> [C, 4]
    reward_maps: Callable    # state -> {"irl": [C, 4], "l2": [C], "tdil": [C]} (+ "tdil_ms", "tdil_k{k}")
    td_probs: Callable       # td_params -> [C, C] D(s_i, s_j)
    ms_probs: Callable       # ms_params -> [K, C, C] D^(k)(s_i, s_j) (multistep_ks)


def compact(env: GridWorld, tr: Transition) -> Transition:
    """A transition as the replay buffer stores it: cells and the action as index floats [..., 1]."""
    as_index = lambda x: x[..., None].astype(jnp.float32)
    return tr.replace(obs=as_index(env.cell_of(tr.obs)), action=as_index(jnp.argmax(tr.action, -1)),
                      next_obs=as_index(env.cell_of(tr.next_obs)))


def expand(env: GridWorld, tr: Transition) -> Transition:
    """Inverse of `compact`: one-hot observations and actions again."""
    idx = lambda x: x[..., 0].astype(jnp.int32)
    return tr.replace(obs=env.observe(idx(tr.obs)),
                      action=jax.nn.one_hot(idx(tr.action), NUM_ACTIONS, dtype=jnp.float32),
                      next_obs=env.observe(idx(tr.next_obs)))


def expert_on_device(env: GridWorld) -> Expert:
    demo = env.expert_demo()
    return Expert(obs=jnp.asarray(demo.obs), action=jnp.asarray(demo.action_onehot),
                  action_index=jnp.asarray(demo.actions, jnp.int32),
                  next_obs=jnp.asarray(demo.next_obs),
                  next_cell=jnp.asarray(demo.next_cells, jnp.int32))
