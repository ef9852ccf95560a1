"""The grid world's trainer: discrete SAC on the paper's reward choices (§3, Fig. 1-2).

The rewards are R_IRL = D_gail(s, a), R_L2(s') (geometric), R_TDIL(s') = sum_j D_hat(s', s^e_j)
(Eq. 7) and the multi-step R_tot (appendix A5), with or without BC. `METHODS` and
`MULTISTEP_METHODS` pick them by weights in `hparams`, so every method is the same compiled
program and a comparison is one `vmap` over methods x seeds (`train_methods`). `make_trainer`
builds `init`, `prefill` and `train_chunk` (a `lax.scan` of `train_step`, docs/DESIGN.md §7 order)
from the losses of `losses.py` and the library's discriminator losses and rewards. The
iteration, and the settings that differ from docs/DESIGN.md with the measurements behind them:
docs/GRIDWORLD.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from tdil_jax import buffer as buffer_lib
from tdil_jax import discriminator as disc_lib
from tdil_jax import rewards as rewards_lib
from tdil_jax.gridworld import env as env_lib
from tdil_jax.gridworld.env import NUM_ACTIONS, GridConfig, GridState, GridWorld
from tdil_jax.gridworld.losses import make_losses
from tdil_jax.networks import PairDiscriminator
from tdil_jax.config import default_multistep_weights
from tdil_jax.sac import SACState, adam, grad_step
from tdil_jax.types import Transition

# name -> reward/loss weights; every method runs the same train_step.
METHODS: dict[str, dict[str, float]] = {
    "bc":      dict(w_irl=0.0, w_l2=0.0, w_tdil=0.0, bc_weight=1.0, sac_weight=0.0),
    "irl":     dict(w_irl=1.0, w_l2=0.0, w_tdil=0.0, bc_weight=0.0, sac_weight=1.0),
    "l2":      dict(w_irl=0.0, w_l2=1.0, w_tdil=0.0, bc_weight=0.0, sac_weight=1.0),
    "tdil":    dict(w_irl=0.0, w_l2=0.0, w_tdil=1.0, bc_weight=0.0, sac_weight=1.0),
    "tdil_bc": dict(w_irl=0.0, w_l2=0.0, w_tdil=1.0, bc_weight=1.0, sac_weight=1.0),
    "l2_bc":   dict(w_irl=0.0, w_l2=1.0, w_tdil=0.0, bc_weight=1.0, sac_weight=1.0),
}
# multi-step expert proximity (appendix A5): they need `multistep_ks`
MULTISTEP_METHODS: dict[str, dict[str, float]] = {
    "tdil_ms":    dict(w_irl=0.0, w_l2=0.0, w_tdil=0.0, w_ms=1.0, bc_weight=0.0, sac_weight=1.0),
    "tdil_ms_bc": dict(w_irl=0.0, w_l2=0.0, w_tdil=0.0, w_ms=1.0, bc_weight=1.0, sac_weight=1.0),
}
ALL_METHODS = {**METHODS, **MULTISTEP_METHODS}


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """Discrete SAC + discriminators for the grid. Change it with `dataclasses.replace`.

    Attributes:
        hidden_sizes: each Q head (a ReLU MLP on the one-hot observation).
        actor_hidden_sizes: the policy; () is a table of logits [cells, 4].
        disc_hidden_sizes: transition and GAIL discriminators.
        num_envs: parallel episodes stepped per iteration.
        iterations: train_steps of a run (each: num_envs env steps + one update).
        chunk_iterations: train_steps per jitted chunk.
        warmup_iterations: env steps (x num_envs) from the untrained policy before updates.
        batch_size: agent and expert batch size.
        buffer_size: replay capacity (FIFO).
        gamma: discount.
        tau: critic Polyak rate.
        disc_tau: D_hat Polyak rate (docs/DESIGN.md §2: 1e-4; faster here because runs are short).
        alpha_pos: positive-sample weight of the transition discriminator loss (Eq. 8).
        hard_negatives: use the reversed pairs (s', s) as negatives (Eq. 10).
        lr: Adam learning rate of the critic, log alpha and D_gail.
        actor_lr: Adam learning rate of the policy.
        disc_lr: Adam learning rate of the transition discriminator (with alpha_pos = 0.99
            the easy negatives weigh 0.01, so D needs a larger step to learn them in a
            short run).
        normalize_rewards: divide R_TDIL by N (the demo's length) and R_L2 by its largest
            magnitude on the grid, so that every method's reward is O(1). With the
            temperature tuned automatically a constant reward scale leaves the soft-optimal
            policy unchanged; it only keeps Q within reach of Adam's step size.
        init_alpha: initial SAC temperature.
        target_entropy_ratio: H_target as a fraction of log 4.
        expert_critic_step: a second critic step on the expert batch (docs/DESIGN.md §7 step 6).
        reward_path: `tdil_reward` path ("faithful" or "split").
        multistep_ks: the k set of the multi-step discriminators D^(k) (strictly increasing,
            starting with 1); empty: none. When set, every run also trains them (one network,
            a head per k, on k-step pairs of its own buffer) for the `tdil_ms` methods.
        multistep_weights: w_k of R_tot; empty: 1 / (k |K|) (`default_multistep_weights`).
        multistep_separate: one network per k instead of one network with a head per k
            (the comparison of docs/MULTISTEP.md).
        multistep_hidden_sizes: D^(k)'s hidden layers; empty: `disc_hidden_sizes`.
        exact_rewards: R_TDIL and R_tot from the exact reachability (D* and D^(k)*) instead
            of the learned D_hat (which still trains): separates what a reward rewards from
            how well D learns it.
        methods: the methods a run trains (keys of METHODS or MULTISTEP_METHODS).
        seeds: seeds per method.
        seed: the base seed.
    """

    hidden_sizes: tuple[int, ...] = (64,)
    actor_hidden_sizes: tuple[int, ...] = ()
    disc_hidden_sizes: tuple[int, ...] = (64,)
    num_envs: int = 8
    iterations: int = 1200
    chunk_iterations: int = 200
    warmup_iterations: int = 250
    batch_size: int = 128
    buffer_size: int = 20000
    gamma: float = 0.95
    tau: float = 0.1
    disc_tau: float = 0.05
    alpha_pos: float = 0.9
    hard_negatives: bool = False
    lr: float = 3e-3
    actor_lr: float = 1e-2
    disc_lr: float = 1e-2
    normalize_rewards: bool = True
    init_alpha: float = 0.1
    target_entropy_ratio: float = 0.5
    expert_critic_step: bool = True
    reward_path: str = "split"
    multistep_ks: tuple[int, ...] = ()
    multistep_weights: tuple[float, ...] = ()
    multistep_separate: bool = False
    multistep_hidden_sizes: tuple[int, ...] = ()
    exact_rewards: bool = False
    methods: tuple[str, ...] = tuple(METHODS)
    seeds: int = 2
    seed: int = 0

    def __post_init__(self):
        unknown = [m for m in self.methods if m not in ALL_METHODS]
        if unknown:
            raise ValueError(f"unknown methods {unknown}; known: {', '.join(ALL_METHODS)}")
        if self.iterations % self.chunk_iterations:
            raise ValueError("iterations must be a multiple of chunk_iterations")
        if not 0.0 < self.alpha_pos < 1.0:
            raise ValueError(f"alpha_pos must be in (0, 1), got {self.alpha_pos}")
        if self.reward_path not in ("faithful", "split"):
            raise ValueError(f"reward_path must be 'faithful' or 'split', got {self.reward_path!r}")
        if min(self.num_envs, self.batch_size, self.seeds, self.iterations) < 1:
            raise ValueError("num_envs, batch_size, seeds and iterations must be >= 1")
        ks = self.multistep_ks
        if ks and (ks[0] != 1 or any(a >= b for a, b in zip(ks, ks[1:]))):
            raise ValueError(f"multistep_ks must be strictly increasing from 1, e.g. (1, 2, 4); got {ks}")
        if self.multistep_weights and len(self.multistep_weights) != len(ks):
            raise ValueError(f"multistep_weights needs one weight per k of {ks}, got {self.multistep_weights}")
        if not ks and any(m in MULTISTEP_METHODS for m in self.methods):
            raise ValueError("the tdil_ms methods need multistep_ks, e.g. multistep_ks=(1, 2, 4)")

    @property
    def effective_multistep_weights(self) -> tuple[float, ...]:
        return self.multistep_weights or default_multistep_weights(self.multistep_ks)


class CellMLP(nn.Module):
    """A ReLU MLP on a one-hot cell observation, its first layer read as a table row.

    Dense(one_hot(c)) = W[c] + b, so the first layer is an `nn.Embed` lookup: the same
    function as `tdil_jax.networks.MLP` on the one-hot vector, without multiplying by the
    zeros. With no hidden layers it is a plain table [num_cells, out_size]."""

    num_cells: int
    hidden_sizes: Sequence[int]
    out_size: int

    @nn.compact
    def __call__(self, obs):
        cell = jnp.argmax(obs[..., : self.num_cells], axis=-1)
        sizes = tuple(self.hidden_sizes)
        if not sizes:
            return nn.Embed(self.num_cells, self.out_size)(cell)
        x = nn.relu(nn.Embed(self.num_cells, sizes[0])(cell))
        for h in sizes[1:]:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out_size)(x)


class TwinQ(nn.Module):
    """Two Q heads over the 4 moves: [..., 2, 4]."""

    num_cells: int
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs):
        return jnp.stack([CellMLP(self.num_cells, self.hidden_sizes, NUM_ACTIONS)(obs),
                          CellMLP(self.num_cells, self.hidden_sizes, NUM_ACTIONS)(obs)], axis=-2)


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


def method_hparams(cfg: AgentConfig, method: str) -> dict[str, jax.Array]:
    """The dynamic scalars of one method (weights of METHODS plus the coefficients)."""
    hp = {"w_ms": 0.0, **ALL_METHODS[method], "gamma": cfg.gamma, "tau": cfg.tau, "disc_tau": cfg.disc_tau,
          "alpha_pos": cfg.alpha_pos}
    hp = {k: jnp.float32(v) for k, v in hp.items()}
    if cfg.multistep_ks:
        hp["ms_weights"] = jnp.asarray(cfg.effective_multistep_weights, jnp.float32)
    return hp


def expert_on_device(env: GridWorld) -> Expert:
    demo = env.expert_demo()
    return Expert(obs=jnp.asarray(demo.obs), action=jnp.asarray(demo.action_onehot),
                  action_index=jnp.asarray(demo.actions, jnp.int32),
                  next_obs=jnp.asarray(demo.next_obs),
                  next_cell=jnp.asarray(demo.next_cells, jnp.int32))


def l2_reward_map(env: GridWorld) -> jax.Array:
    """R_L2 per cell: minus the Euclidean distance to the nearest expert state, [C]."""
    demo = env.expert_demo()
    expert_xy = env.xy_np[np.unique(np.concatenate([demo.cells, demo.next_cells]))]
    d = np.linalg.norm(env.xy_np[:, None, :] - expert_xy[None, :, :], axis=-1)
    return jnp.asarray(-d.min(axis=1), jnp.float32)


def multistep_network(cfg: AgentConfig):
    """(init(key, obs) -> params, logit(params, x, y) -> [..., K]) of the multi-step D^(k):
    one network with a head per k, or (`multistep_separate`) K networks whose params are
    stacked on a leading axis and applied with vmap. (None, None) without multistep_ks."""
    K = len(cfg.multistep_ks)
    if not K:
        return None, None
    hidden = tuple(cfg.multistep_hidden_sizes or cfg.disc_hidden_sizes)
    if not cfg.multistep_separate:
        net = PairDiscriminator(hidden, num_heads=K)
        return (lambda key, obs: net.init(key, obs, obs)), net.apply
    net = PairDiscriminator(hidden)

    def init(key, obs):
        return jax.vmap(lambda k: net.init(k, obs, obs))(jax.random.split(key, K))

    def logit(params, x, y):
        return jnp.moveaxis(jax.vmap(lambda p: net.apply(p, x, y))(params), 0, -1)

    return init, logit


def make_trainer(grid_cfg: GridConfig = GridConfig(), cfg: AgentConfig = AgentConfig()) -> GridTrainer:
    """Builds the env, networks and the jitted `init`, `prefill` and `train_chunk`.

    The returned functions act on one run; `train_methods` vmaps them over methods x seeds."""
    env = GridWorld(grid_cfg)
    expert = expert_on_device(env)
    l2_map = l2_reward_map(env)
    all_obs = env.all_obs()                                          # [C, d]
    actor = CellMLP(env.num_cells, cfg.actor_hidden_sizes, NUM_ACTIONS)
    critic = TwinQ(env.num_cells, cfg.hidden_sizes)
    td, gail = PairDiscriminator(cfg.disc_hidden_sizes), PairDiscriminator(cfg.disc_hidden_sizes)
    opt, actor_opt, td_opt = adam(cfg.lr), adam(cfg.actor_lr), adam(cfg.disc_lr)
    n_expert = expert.obs.shape[0]
    tdil_scale = 1.0 / n_expert if cfg.normalize_rewards else 1.0
    l2_scale = 1.0 / float(jnp.max(jnp.abs(l2_map))) if cfg.normalize_rewards else 1.0
    losses = make_losses(actor, critic, cfg.target_entropy_ratio * np.log(NUM_ACTIONS))
    B, E = cfg.batch_size, cfg.num_envs

    td_logit = lambda p, x, y: td.apply(p, x, y)
    gail_logit = lambda p, s, a: gail.apply(p, s, a)
    ms_init, ms_logit = multistep_network(cfg)     # (None, None) without multistep_ks
    ms_ks = tuple(cfg.multistep_ks)

    def init(key, hparams) -> GridTrainState:
        k_actor, k_critic, k_td, k_gail, k_env, k_train = jax.random.split(key, 6)
        if ms_ks:
            k_train, k_ms = jax.random.split(k_train)
        obs, act = jnp.zeros((1, env.obs_size)), jnp.zeros((1, NUM_ACTIONS))
        actor_params = actor.init(k_actor, obs)
        critic_params = critic.init(k_critic, obs)
        log_alpha = jnp.log(jnp.float32(cfg.init_alpha))
        sac = SACState(actor_params=actor_params, critic_params=critic_params,
                       target_critic_params=critic_params, log_alpha=log_alpha,
                       actor_opt_state=actor_opt.init(actor_params),
                       critic_opt_state=opt.init(critic_params),
                       alpha_opt_state=opt.init(log_alpha))
        td_params = td.init(k_td, obs, obs)
        gail_params = gail.init(k_gail, obs, act)
        ms_params = ms_init(k_ms, obs) if ms_ks else None
        disc = DiscState(td_params=td_params, td_target_params=td_params,
                         td_opt_state=td_opt.init(td_params), gail_params=gail_params,
                         gail_opt_state=opt.init(gail_params), ms_params=ms_params,
                         ms_target_params=ms_params, ms_opt_state=td_opt.init(ms_params) if ms_ks else None)
        return GridTrainState(sac=sac, disc=disc,
                              buffer=buffer_lib.init(cfg.buffer_size, 1, 1),
                              env_state=env.reset(k_env, (E,)), key=k_train, step=jnp.int32(0),
                              hparams=hparams)

    # Acting -------------------------------------------------------------------------------
    def act_insert(actor_params, env_state, buf, key):
        k_act, k_reset = jax.random.split(key)
        logits = actor.apply(actor_params, env.observe(env_state.cell))      # [E, 4]
        action = jax.random.categorical(k_act, logits)
        env_state, tr = env.step(env_state, action, k_reset)
        return env_state, buffer_lib.insert(buf, compact(env, tr))

    def prefill(state: GridTrainState) -> GridTrainState:
        def body(carry, k):
            env_state, buf = carry
            return act_insert(state.sac.actor_params, env_state, buf, k), None

        key, k_prefill = jax.random.split(state.key)
        (env_state, buf), _ = jax.lax.scan(body, (state.env_state, state.buffer),
                                           jax.random.split(k_prefill, cfg.warmup_iterations))
        return state.replace(env_state=env_state, buffer=buf, key=key)

    # Rewards ------------------------------------------------------------------------------
    exact = {k: jnp.asarray(env_lib.reachability_within(grid_cfg, k)[:, np.asarray(expert.next_cell)]
                            .sum(axis=1), jnp.float32) for k in (1, *ms_ks)}       # R^(k) with D^(k)*, [C]

    def tdil_map(td_target_params):
        """R_TDIL of arriving in each cell, [C] (Eq. 7 via `tdil_reward`)."""
        if cfg.exact_rewards:
            return exact[1]
        return rewards_lib.tdil_reward(td_logit, td_target_params, all_obs, expert.next_obs,
                                       cfg.reward_path)

    def ms_map(ms_target_params, hp):
        """R_tot of arriving in each cell, [C] (R_tot = sum_k w_k R^(k), appendix A5)."""
        if cfg.exact_rewards:
            return sum(hp["ms_weights"][i] * exact[k] for i, k in enumerate(ms_ks))
        return rewards_lib.tdil_reward(ms_logit, ms_target_params, all_obs, expert.next_obs, "faithful",
                                       hp["ms_weights"])

    def reward(hp, disc: DiscState, r_tdil_map, obs, action, next_obs, r_ms_map=None):
        nxt = env.cell_of(next_obs)
        r_irl = rewards_lib.gail_reward(gail_logit, disc.gail_params, obs, action)
        r = (hp["w_irl"] * r_irl + hp["w_l2"] * l2_scale * l2_map[nxt]
             + hp["w_tdil"] * tdil_scale * r_tdil_map[nxt])
        return r if r_ms_map is None else r + hp["w_ms"] * tdil_scale * r_ms_map[nxt]

    # One iteration ------------------------------------------------------------------------
    def train_step(state: GridTrainState, _):
        (key, k_env, k_td, k_gail_agent, k_gail_expert, k_agent, k_expert,
         k_actor_batch) = jax.random.split(state.key, 8)
        if ms_ks:  # the k-step pairs of D^(k) get a key of their own
            key, k_ms = jax.random.split(key)
        hp, sac, disc = state.hparams, state.sac, state.disc

        # 1. act in E envs and store the transitions
        env_state, buf = act_insert(sac.actor_params, state.env_state, state.buffer, k_env)

        # 2. transition discriminator on agent transitions (Eq. 8-10), then D_hat (Polyak)
        tb = expand(env, buffer_lib.sample(buf, k_td, B))
        td_params, td_opt_state, _, m_td = grad_step(
            lambda p: disc_lib.td_loss(td_logit, p, tb.obs, tb.next_obs, hp["alpha_pos"],
                                       cfg.hard_negatives),
            disc.td_params, disc.td_opt_state, td_opt)
        td_target = disc_lib.target_update(td_params, disc.td_target_params, hp["disc_tau"])

        # 3. GAIL discriminator: expert (s, a) vs agent (s, a)
        gb = expand(env, buffer_lib.sample(buf, k_gail_agent, B))
        ei = jax.random.randint(k_gail_expert, (B,), 0, expert.obs.shape[0])
        gail_params, gail_opt_state, _, m_gail = grad_step(
            lambda p: disc_lib.gail_loss(gail_logit, p, expert.obs[ei], expert.action[ei],
                                         gb.obs, gb.action),
            disc.gail_params, disc.gail_opt_state, opt)
        disc = disc.replace(td_params=td_params, td_target_params=td_target, td_opt_state=td_opt_state,
                            gail_params=gail_params, gail_opt_state=gail_opt_state)

        # 3b. multi-step D^(k): head k = 1 on the one-step batch, k > 1 on k-step pairs
        m_ms = {}
        if ms_ks:
            pairs = [(tb.obs, tb.next_obs)]
            for kk, k in zip(jax.random.split(k_ms, len(ms_ks) - 1), ms_ks[1:]):
                pb = buffer_lib.sample_k_step(buf, kk, B, k, E)
                pairs.append((env.observe(pb.obs[:, 0].astype(jnp.int32)),
                              env.observe(pb.next_obs[:, 0].astype(jnp.int32))))
            ms_params, ms_opt_state, _, m_ms = grad_step(
                lambda p: disc_lib.multistep_td_loss(ms_logit, p, pairs, ms_ks, hp["alpha_pos"],
                                                     cfg.hard_negatives),
                disc.ms_params, disc.ms_opt_state, td_opt)
            disc = disc.replace(ms_params=ms_params, ms_opt_state=ms_opt_state,
                                ms_target_params=disc_lib.target_update(ms_params, disc.ms_target_params,
                                                                        hp["disc_tau"]))
            m_ms = {"ms/" + k: v for k, v in m_ms.items()}

        # 4. batches and rewards (from D_hat and the new D_gail)
        ab = expand(env, buffer_lib.sample(buf, k_agent, B))                  # leaves [B, ...]
        xi = jax.random.randint(k_expert, (B,), 0, expert.obs.shape[0])
        e_obs, e_act, e_next = expert.obs[xi], expert.action[xi], expert.next_obs[xi]
        r_map = tdil_map(td_target)                                           # [C]
        r_ms = ms_map(disc.ms_target_params, hp) if ms_ks else None           # [C]
        r_agent = reward(hp, disc, r_map, ab.obs, ab.action, ab.next_obs, r_ms)   # [B]
        r_expert = reward(hp, disc, r_map, e_obs, e_act, e_next, r_ms)            # [B]

        # 5. critic on the agent batch, then on the expert batch
        alpha = jnp.exp(sac.log_alpha)
        c_params, c_opt, c_loss, m_c = grad_step(
            losses.critic_loss, sac.critic_params, sac.critic_opt_state, opt, sac.target_critic_params,
            sac.actor_params, alpha, ab.obs, ab.action, r_agent, ab.next_obs, hp["gamma"])
        sac = sac.replace(critic_params=c_params, critic_opt_state=c_opt)
        if cfg.expert_critic_step:
            c_params, c_opt, _, _ = grad_step(
                losses.critic_loss, sac.critic_params, sac.critic_opt_state, opt, sac.target_critic_params,
                sac.actor_params, alpha, e_obs, e_act, r_expert, e_next, hp["gamma"])
            sac = sac.replace(critic_params=c_params, critic_opt_state=c_opt)

        # 6. actor (soft policy improvement x sac_weight + BC x bc_weight), then alpha
        bi = jax.random.randint(k_actor_batch, (B,), 0, expert.obs.shape[0])
        a_params, a_opt, _, m_a = grad_step(
            losses.actor_loss, sac.actor_params, sac.actor_opt_state, actor_opt, sac.critic_params, alpha,
            ab.obs, expert.obs[bi], expert.action[bi], hp["sac_weight"], hp["bc_weight"])
        log_alpha, al_opt, _, _ = grad_step(losses.alpha_loss, sac.log_alpha, sac.alpha_opt_state, opt,
                                            m_a["entropy"])
        sac = sac.replace(actor_params=a_params, actor_opt_state=a_opt, log_alpha=log_alpha,
                          alpha_opt_state=al_opt)

        # 7. critic target
        sac = sac.replace(target_critic_params=optax.incremental_update(
            sac.critic_params, sac.target_critic_params, hp["tau"]))

        # 8. the greedy rollout from the evaluation start (paper Fig. 2)
        greedy = jnp.argmax(actor.apply(sac.actor_params, all_obs), axis=-1)  # [C]
        _, steps = env.greedy_rollout(greedy)
        m_starts = {}
        if env.start_cells is not None:   # greedy steps from every configured start cell
            m_starts["steps_from_starts"] = jax.vmap(lambda c: env.greedy_rollout(greedy, c)[1])(env.start_cells)
        metrics = {**m_td, **m_gail, **m_ms, **m_starts, "critic_loss": c_loss, "q": m_c["q"],
                   "entropy": m_a["entropy"], "bc_ce": m_a["bc_ce"], "alpha": jnp.exp(log_alpha),
                   "reward/agent": jnp.mean(r_agent), "reward/expert": jnp.mean(r_expert),
                   "steps_to_goal": steps}
        state = state.replace(sac=sac, disc=disc, buffer=buf, env_state=env_state, key=key,
                              step=state.step + 1)
        return state, metrics

    def train_chunk(state: GridTrainState):
        return jax.lax.scan(train_step, state, None, length=cfg.chunk_iterations)

    def policy_probs(actor_params):
        return jax.nn.softmax(actor.apply(actor_params, all_obs), axis=-1)

    def reward_maps(state: GridTrainState):
        C = env.num_cells
        obs_rep = jnp.repeat(all_obs, NUM_ACTIONS, axis=0)
        act_rep = jnp.tile(jnp.eye(NUM_ACTIONS), (C, 1))
        irl = rewards_lib.gail_reward(gail_logit, state.disc.gail_params, obs_rep, act_rep)
        maps = {"irl": irl.reshape(C, NUM_ACTIONS), "l2": l2_map,
                "tdil": tdil_map(state.disc.td_target_params)}
        if ms_ks:
            maps["tdil_ms"] = ms_map(state.disc.ms_target_params, state.hparams)
            per_k = rewards_lib.head_rewards(ms_logit, state.disc.ms_target_params, all_obs, expert.next_obs)
            maps.update({f"tdil_k{k}": per_k[:, i] for i, k in enumerate(ms_ks)})
        return maps

    def td_probs(td_params):
        return jax.vmap(lambda x: jax.nn.sigmoid(td_logit(
            td_params, jnp.broadcast_to(x, all_obs.shape), all_obs)))(all_obs)

    def ms_probs(ms_params):
        logits = jax.vmap(lambda x: ms_logit(ms_params, jnp.broadcast_to(x, all_obs.shape), all_obs))(all_obs)
        return jnp.moveaxis(jax.nn.sigmoid(logits), -1, 0)                    # [K, C, C]

    return GridTrainer(env=env, agent_cfg=cfg, expert=expert, l2_map=l2_map, init=init,
                       prefill=prefill, train_chunk=train_chunk, policy_probs=policy_probs,
                       reward_maps=reward_maps, td_probs=td_probs, ms_probs=jax.jit(ms_probs))


# Running several methods at once ---------------------------------------------------------
class RunResult(NamedTuple):
    """Results of `train_methods`: leading axes [methods, seeds] on every array."""

    methods: tuple[str, ...]
    state: GridTrainState
    metrics: dict            # name -> [M, S, iterations, ...]
    wall_s: float            # training wall time (compile included)


def stacked_hparams(cfg: AgentConfig) -> dict[str, jax.Array]:
    """hparams with leading axes [methods, seeds]."""
    per = [method_hparams(cfg, m) for m in cfg.methods]
    stacked = {k: jnp.stack([p[k] for p in per]) for k in per[0]}                 # [M, ...]
    return {k: jnp.broadcast_to(v[:, None], (len(per), cfg.seeds, *v.shape[1:])) for k, v in stacked.items()}


def run_keys(seed: int, n: int) -> jax.Array:
    """n typed PRNG keys of the 'rbg' implementation (cheap to compile on CPU, unlike the
    default threefry, whose unrolled hash dominates the compile time of small programs)."""
    return jax.random.split(jax.random.key(seed, impl="rbg"), n)


def train_methods(trainer: GridTrainer, log: Callable[[str], None] | None = None) -> RunResult:
    """Trains every method of the config for `seeds` seeds, all in one vmapped program.

    Seeds are shared across methods (seed s of every method starts from the same networks
    and the same key stream)."""
    import time

    cfg = trainer.agent_cfg
    M, S = len(cfg.methods), cfg.seeds
    t0 = time.perf_counter()
    hparams = stacked_hparams(cfg)                                     # leaves [M, S]

    def start(keys):
        # init once per seed (every method of a seed starts from the same networks), then
        # give each method its own copy and weights, and prefill the buffers
        state = jax.vmap(trainer.init)(keys, jax.tree_util.tree_map(lambda x: x[0], hparams))
        state = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x[None], (M, *x.shape)), state)
        return jax.vmap(jax.vmap(trainer.prefill))(state.replace(hparams=hparams))

    state = jax.jit(start)(run_keys(cfg.seed, S))
    chunk = jax.jit(jax.vmap(jax.vmap(trainer.train_chunk)), donate_argnums=0)
    chunks = []
    for c in range(cfg.iterations // cfg.chunk_iterations):
        state, m = chunk(state)
        chunks.append(m)
        if log is not None:
            steps = np.asarray(m["steps_to_goal"])[..., -1].mean(axis=1)
            log(f"chunk {c + 1}/{cfg.iterations // cfg.chunk_iterations}  "
                f"{time.perf_counter() - t0:5.1f}s  steps to goal: "
                + "  ".join(f"{n}={s:.0f}" for n, s in zip(cfg.methods, steps)))
    metrics = {k: np.concatenate([np.asarray(m[k]) for m in chunks], axis=2) for k in chunks[0]}  # [M, S, T, ...]
    jax.block_until_ready(state)
    return RunResult(methods=cfg.methods, state=state, metrics=metrics,
                     wall_s=time.perf_counter() - t0)


def select(result: RunResult, method: str, seed: int = 0) -> GridTrainState:
    """The train state of one (method, seed) of a `RunResult`."""
    m = result.methods.index(method)
    return jax.tree_util.tree_map(lambda x: x[m, seed], result.state)
