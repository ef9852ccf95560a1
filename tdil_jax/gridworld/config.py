"""The grid world's agent config and its methods: reward and loss weights per method
(docs/GRIDWORLD.md "The methods"), so every method is the same compiled program and differs only
in the scalars of `hparams`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from tdil_jax.config import REWARD_PATHS, default_multistep_weights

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
        reward_path: `tdil_reward`'s path, one of `tdil_jax.config.REWARD_PATHS` (docs/DESIGN.md §3).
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
        if self.reward_path not in REWARD_PATHS:
            raise ValueError(f"reward_path must be one of {', '.join(REWARD_PATHS)}, got {self.reward_path!r}")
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


def method_hparams(cfg: AgentConfig, method: str) -> dict[str, jax.Array]:
    """The dynamic scalars of one method (weights of METHODS plus the coefficients)."""
    hp = {"w_ms": 0.0, **ALL_METHODS[method], "gamma": cfg.gamma, "tau": cfg.tau, "disc_tau": cfg.disc_tau,
          "alpha_pos": cfg.alpha_pos}
    hp = {k: jnp.float32(v) for k, v in hp.items()}
    if cfg.multistep_ks:
        hp["ms_weights"] = jnp.asarray(cfg.effective_multistep_weights, jnp.float32)
    return hp


def stacked_hparams(cfg: AgentConfig) -> dict[str, jax.Array]:
    """hparams with leading axes [methods, seeds]."""
    per = [method_hparams(cfg, m) for m in cfg.methods]
    stacked = {k: jnp.stack([p[k] for p in per]) for k in per[0]}                 # [M, ...]
    return {k: jnp.broadcast_to(v[:, None], (len(per), cfg.seeds, *v.shape[1:])) for k, v in stacked.items()}
