"""TDIL: the whole per-step algorithm (docs/DESIGN.md §7) in one pure `train_step`, scanned per chunk.

One iteration: step `num_envs` environments and insert; then G times:
  1. transition-discriminator step on an agent batch, then D_hat <- Polyak(D, 1e-4)
  2. GAIL discriminator step (only when beta > 0)
  3. sample an agent batch and an expert batch; relabel both with R_agg from D_hat
  4. actor + alpha step on agent states whose reward < filter x mean expert reward
  5. critic step on the agent batch; 6. critic step on the expert batch (expert actions)
  7. BC step on expert (s, a) (tdil+bc); 8. critic target update.
With `multistep_ks` (docs/MULTISTEP.md) D has one logit head per k: step 1 trains every
head (k = 1 on the one-step batch, k > 1 on k-step pairs from the buffer) and step 3's
R_TDIL becomes R_tot = sum_k w_k R^(k), the weights read from `hparams`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.config import algorithms
from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.agent import discriminator as disc_lib
from tdil_jax.config import hparams as hparams_lib
from tdil_jax.agent import levers
from tdil_jax.agent import rewards as rewards_lib
from tdil_jax.config.validation import VARIANTS
from tdil_jax.config.hparams import Hparams, opt_state_of
from tdil_jax.agent.networks import Actor, PairDiscriminator
from tdil_jax.agent.rollout import make_config_evaluator
from tdil_jax.agent.sac import adam, grad_step
from tdil_jax.agent.trainer import Trainer, TrainState, UpdateCarry, build_trainer, make_base
from tdil_jax.envs.types import ExpertData, Transition, expert_batch, expert_data, expert_indices, sample_expert  # noqa: F401

# (s', s^e) pairs per block of the amortised relabel: at a 128-wide D that is 128 MiB of fp32
# activations per hidden layer and run (bench/relabel_memory.py measured the peak and the speed)
RELABEL_PAIRS = 1 << 18


@struct.dataclass
class TDILState:
    disc_params: Any
    disc_target_params: Any
    disc_opt_state: Any = opt_state_of("disc_lr")
    gail_params: Any
    gail_opt_state: Any = opt_state_of("gail_lr")   # None when beta = 0 (no GAIL discriminator)
    bc_opt_state: Any = opt_state_of("bc_lr")       # BC's own Adam state (the bc_own_optimizer lever; else None)
    expert: ExpertData
    expert_reward: Any = None   # [N] stored R_TDIL of the demo's next states (relabel_every > 0)
    updates: Any = None         # int32 gradient updates done (the q_start lever only)


class TDIL:
    """Static parts of TDIL (networks, optimisers, switches); methods are pure."""

    def __init__(self, cfg, obs_size: int, action_size: int):
        self.cfg = cfg
        self.ks = tuple(cfg.multistep_ks)        # () : one-step TDIL
        self.k_steps = tuple(k for k in self.ks if k > 1)   # heads trained on k-step pairs
        self.td = PairDiscriminator(tuple(cfg.disc_hidden_sizes), num_heads=len(self.ks) or None)
        self.gail = PairDiscriminator(tuple(cfg.disc_hidden_sizes))
        self.td_opt = adam(cfg.disc_lr)
        self.gail_opt = adam(cfg.gail_lr)
        self.use_gail = cfg.effective_beta > 0
        self.use_bc = cfg.effective_bc_weight > 0
        # levers beyond the paper (config.py): each part is in the program only when switched on
        self.use_q_norm = cfg.q_norm > 0
        self.use_relative = cfg.relative_reward > 0
        self.use_fixed_alpha = cfg.fixed_alpha > 0
        self.use_q_start = cfg.q_start > 0
        self.use_q_start_entropy = cfg.q_start > 0 and cfg.q_start_entropy > 0   # (hparams has it only then)
        self.bc_opt = adam(cfg.bc_lr) if cfg.bc_own_optimizer else None
        self.actor_template = Actor(tuple(cfg.hidden_sizes), action_size)   # BC's own optimiser's shapes
        self.obs_size, self.action_size = obs_size, action_size

    def logit(self, params, x, y):
        return self.td.apply(params, x, y)

    def gail_logit(self, params, s, a):
        return self.gail.apply(params, s, a)

    def hparams(self) -> Hparams:
        """The config's own `Hparams` (a single run's, unswept)."""
        return hparams_lib.build(self.cfg, "tdil")

    def init(self, key, expert: ExpertData) -> TDILState:
        k_td, k_gail = jax.random.split(key)
        obs, act = jnp.zeros((1, self.obs_size)), jnp.zeros((1, self.action_size))
        td_params = self.td.init(k_td, obs, obs)
        gail_params = self.gail.init(k_gail, obs, act) if self.use_gail else None
        amortised = self.cfg.relabel_every > 0
        return TDILState(disc_params=td_params, disc_target_params=td_params,
                         disc_opt_state=self.td_opt.init(td_params), gail_params=gail_params,
                         gail_opt_state=self.gail_opt.init(gail_params) if self.use_gail else None,
                         expert=expert,
                         expert_reward=jnp.zeros((expert.obs.shape[0],)) if amortised else None,
                         updates=jnp.int32(0) if self.use_q_start else None,
                         bc_opt_state=None if self.bc_opt is None else self.bc_opt.init(
                             self.actor_template.init(k_td, obs)))

    def weights(self, hp):
        """w_k of R_tot (multi-step) from the run's hparams; None for one-step TDIL."""
        if not self.ks:
            return None
        if hp is None:
            raise ValueError("multi-step R_tot needs the run's hparams (multistep_weights)")
        return hp["multistep_weights"]

    def tdil_reward(self, t: TDILState, next_obs, hp=None):
        """R_TDIL(s') from D_hat against every expert next state (Eq. 7); with multistep_ks
        R_tot = sum_k w_k R^(k) (appendix A5)."""
        return rewards_lib.tdil_reward(self.logit, t.disc_target_params, next_obs, t.expert.next_obs,
                                       self.cfg.reward_path, self.weights(hp))

    def reward(self, t: TDILState, batch: Transition, hp, r_tdil=None):
        """R_agg of a batch: R_TDIL from D_hat (or the stored `r_tdil`), mixed with D_gail's
        R_IRL when beta > 0."""
        r = self.tdil_reward(t, batch.next_obs, hp) if r_tdil is None else r_tdil
        if self.use_gail:
            r_irl = rewards_lib.gail_reward(self.gail_logit, t.gail_params, batch.obs, batch.action)
            r = rewards_lib.aggregate(r_irl, r, hp["beta"])
        return r

    def k_step_pairs(self, buf, key, batch_size: int):
        """Positives (s_t, s_{t+i}), i <= k, for every head k > 1 (`buffer.sample_k_step`)."""
        keys = jax.random.split(key, len(self.k_steps))
        return [tuple(buffer_lib.sample_k_step(buf, kk, batch_size, k)[:2])
                for kk, k in zip(keys, self.k_steps)]

    def disc_step(self, t: TDILState, agent: Transition, hp, k_step_pairs=()):
        def loss(p):
            if self.ks:
                return disc_lib.multistep_td_loss(self.logit, p, [(agent.obs, agent.next_obs), *k_step_pairs],
                                                  self.ks, hp["alpha_pos"], self.cfg.hard_negatives)
            return disc_lib.td_loss(self.logit, p, agent.obs, agent.next_obs, hp["alpha_pos"],
                                    self.cfg.hard_negatives)
        params, opt, _, m = grad_step(loss, t.disc_params, t.disc_opt_state, self.td_opt)
        target = disc_lib.target_update(params, t.disc_target_params, hp["disc_tau"])
        return t.replace(disc_params=params, disc_opt_state=opt, disc_target_params=target), m

    def gail_step(self, t: TDILState, agent: Transition, expert: Transition):
        def loss(p):
            return disc_lib.gail_loss(self.gail_logit, p, expert.obs, expert.action, agent.obs,
                                      agent.action)
        params, opt, _, m = grad_step(loss, t.gail_params, t.gail_opt_state, self.gail_opt)
        return t.replace(gail_params=params, gail_opt_state=opt), m

    def relabel_block(self, n_expert: int) -> int:
        """Rows per relabel block: RELABEL_PAIRS (s', s^e_j) pairs, so the block's hidden
        activations stay ~RELABEL_PAIRS x width x 4 bytes per layer whatever the demo's size."""
        return max(1, RELABEL_PAIRS // max(1, n_expert))

    def blocked_reward(self, t: TDILState, next_obs, hp=None, filled=None, block=None):
        """R_TDIL of the first `filled` rows of `next_obs` (default: all; zeros after), computed
        `block` rows at a time (default `relabel_block`) in a loop over the filled blocks only, so
        the peak memory is one block's and an early, mostly empty buffer costs little."""
        cap, d = next_obs.shape
        bs = min(block or self.relabel_block(t.expert.next_obs.shape[0]), cap)
        nb = -(-cap // bs)
        padded = jnp.concatenate([next_obs, jnp.zeros((nb * bs - cap, d), next_obs.dtype)])
        filled = cap if filled is None else filled

        def body(i, r):
            xb = jax.lax.dynamic_slice_in_dim(padded, i * bs, bs)
            return jax.lax.dynamic_update_slice_in_dim(r, self.tdil_reward(t, xb, hp), i * bs, 0)

        rewards = jax.lax.fori_loop(0, (filled + bs - 1) // bs, body, jnp.zeros((nb * bs,), jnp.float32))
        return jnp.where(jnp.arange(cap) < filled, rewards[:cap], 0.0)

    def relabel(self, t: TDILState, buf, hp=None, block=None):
        """Amortised relabelling: every filled buffer slot's and every demo transition's R_TDIL
        from the current D_hat, in blocks (`blocked_reward`)."""
        rewards = self.blocked_reward(t, buf.data.next_obs, hp, buf.size, block)
        buf = buf.replace(data=buf.data.replace(reward=rewards.astype(buf.data.reward.dtype)))
        return t.replace(expert_reward=self.blocked_reward(t, t.expert.next_obs, hp, block=block)), buf

    def score(self, score_params, next_obs):
        """Sum_j D(s', s^e_j) per row: the blind-selection score of docs/DESIGN.md §8 (multi-step:
        sum_k w_k sum_j D^(k)(s', s^e_j), the R_tot of D). `score_params` = (D's params,
        expert next states, w_k or None)."""
        params, expert_next, weights = score_params
        if weights is not None:
            return rewards_lib.tdil_reward(None, params, next_obs, expert_next, "split", weights)
        return jnp.sum(rewards_lib.pair_probs_split(params, next_obs, expert_next), axis=-1)


def make_tdil_trainer(cfg, demo, env=None) -> Trainer:
    """The TDIL trainer for `cfg` and a loaded `Demo` (validated against the env's sizes)."""
    env, benv, sac = make_base(cfg, env)
    tdil = TDIL(cfg, benv.obs_size, benv.action_size)
    B = cfg.batch_size
    expert0 = expert_data(demo)
    amortised = cfg.relabel_every > 0

    def at_insert(t: TDILState, tr: Transition, hp):
        """Amortised path: a new transition's stored reward is R_TDIL from the current D_hat."""
        return t, tr.replace(reward=tdil.tdil_reward(t, tr.next_obs, hp))

    def every_iteration(t: TDILState, buf, hp, iteration):
        """Amortised path: relabel the buffer and the demo every `relabel_every` iterations."""
        return jax.lax.cond(iteration % cfg.relabel_every == 0, lambda a: tdil.relabel(*a, hp),
                            lambda a: a, (t, buf))

    def one_update(c: UpdateCarry, k):
        sac_state, t, buf, hp = c
        if tdil.k_steps:  # multi-step: the k > 1 heads' pairs get a key of their own
            k, k_multistep = jax.random.split(k)
        k_dbatch, k_gbatch, k_abatch, k_ebatch, k_actor, k_critic, k_critic_e = jax.random.split(k, 7)
        # 1. transition discriminator + target
        k_pairs = tdil.k_step_pairs(buf, k_multistep, B) if tdil.k_steps else ()
        t, m_td = tdil.disc_step(t, buffer_lib.sample(buf, k_dbatch, B), hp, k_pairs)
        m = dict(m_td)
        # 2. GAIL discriminator
        if tdil.use_gail:  # its own key per draw; split from k_gbatch so the other keys stay put
            k_gagent, k_gexpert = jax.random.split(k_gbatch)
            t, m_g = tdil.gail_step(t, buffer_lib.sample(buf, k_gagent, B),
                                    sample_expert(t.expert, k_gexpert, B))
            m.update(m_g)
        # 3. batches and rewards from D_hat
        agent = buffer_lib.sample(buf, k_abatch, B)
        e_idx = expert_indices(t.expert, k_ebatch, B)
        expert = expert_batch(t.expert, e_idx)
        if amortised:  # stored R_TDIL (insert time / last relabel)
            rt_agent, rt_expert = agent.reward, t.expert_reward[e_idx]
        else:
            rt_agent, rt_expert = tdil.tdil_reward(t, agent.next_obs, hp), tdil.tdil_reward(t, expert.next_obs, hp)
        if tdil.use_relative:  # (lever) R_TDIL over the expert batch's mean R_TDIL
            rt_agent, rt_expert = rewards_lib.relative(rt_agent, rt_expert, hp["relative_reward"])
        r_agent = tdil.reward(t, agent, hp, r_tdil=rt_agent)   # with a fresh R_IRL when beta > 0
        r_expert = tdil.reward(t, expert, hp, r_tdil=rt_expert)
        alpha = levers.temperature(sac_state, hp, tdil.use_fixed_alpha)   # (lever) None: SAC's own
        # 4. actor + alpha on filtered agent states (lever: on the demo batch's states, unfiltered)
        if cfg.actor_states == "expert":
            actor_obs, keep = expert.obs, jnp.ones_like(r_expert)
        else:
            actor_obs, keep = agent.obs, rewards_lib.actor_filter_mask(r_agent, r_expert, hp["actor_filter"])
        gate = None
        if tdil.use_q_start:  # (lever) a BC warm start: SAC's actor loss and alpha off for q_start updates
            gate = (t.updates >= hp["q_start"]).astype(jnp.float32)
            t = t.replace(updates=t.updates + 1)
            m["actor_q_on"] = gate
        bc_in_actor = (expert.obs, expert.action, hp["bc_weight"]) if tdil.use_bc and cfg.bc_in_actor else None
        sac_state, m_a = levers.actor_alpha_step(sac, sac_state, actor_obs, k_actor, keep, alpha=alpha,
                                                 q_norm=hp["q_norm"] if tdil.use_q_norm else None,
                                                 bc=bc_in_actor, gate=gate, q_only=cfg.q_norm_scope == "q",
                                                 hold=(sac.target_entropy, hp["q_start_entropy"]) if tdil.use_q_start_entropy else None)
        # 5-6. critic on agent batch, then on expert batch (lever: no entropy term in their target)
        alpha_y = alpha if cfg.critic_entropy else 0.0
        sac_state, m_c = sac.critic_step(sac_state, agent, k_critic, hp, reward=r_agent, alpha=alpha_y)
        if cfg.expert_critic_step:
            sac_state, m_ce = sac.critic_step(sac_state, expert, k_critic_e, hp, reward=r_expert, alpha=alpha_y)
            m["expert_critic_loss"] = m_ce["critic_loss"]
        # 7. BC (in step 4's loss instead with the bc_in_actor lever)
        if tdil.use_bc and not cfg.bc_in_actor:
            if tdil.bc_opt is None:
                sac_state, m_bc = sac.bc_step(sac_state, expert.obs, expert.action, hp["bc_weight"])
            else:  # (lever) BC's own Adam state
                params, bc_opt, _, m_bc = grad_step(sac.bc_loss, sac_state.actor_params, t.bc_opt_state, tdil.bc_opt,
                                                    expert.obs, expert.action, hp["bc_weight"])
                sac_state, t = sac_state.replace(actor_params=params), t.replace(bc_opt_state=bc_opt)
            m.update(m_bc)
        # 8. critic target
        sac_state = sac.target_update(sac_state, hp)
        m.update(m_a, **m_c, **{"reward/agent": jnp.mean(r_agent), "reward/expert": jnp.mean(r_expert),
                                "actor_filter_kept": jnp.mean(keep)})
        return c._replace(sac=sac_state, extra=t), m

    evaluator = make_config_evaluator(cfg, env, sac.act_deterministic, score_fn=tdil.score)

    def evaluate(state: TrainState, key):
        t = state.extra
        score_params = (t.disc_params, t.expert.next_obs, tdil.weights(state.hparams))
        out = evaluator(state.sac.actor_params, key, score_params)
        out["expert_score"] = jnp.sum(tdil.score(score_params, t.expert.next_obs))
        return out

    return build_trainer(cfg, env, benv, sac, one_update, "tdil", init_extra=lambda k: tdil.init(k, expert0),
                         evaluate=evaluate, keep=lambda t: {"disc": t.disc_params},
                         on_transition=at_insert if amortised else None,
                         on_iteration=every_iteration if amortised else None)



def selected_disc(cfg, obs_size: int, action_size: int) -> dict:
    """A selected model's discriminator, built as training builds it (one head per k of a
    multi-step run): the shapes `evaluate` restores into."""
    z = jnp.zeros((1, obs_size))
    return {"disc": TDIL(cfg, obs_size, action_size).td.init(jax.random.PRNGKey(0), z, z)}


def blind_scorer(cfg, obs_size: int, action_size: int):
    """(score_fn, params_of) of blind selection: the episode score is `TDIL.score`, its params
    the selected model's D, the demo's next states and the config's head weights."""
    tdil = TDIL(cfg, obs_size, action_size)
    return tdil.score, lambda selected, demo_next: (selected["disc"], demo_next, tdil.weights(tdil.hparams()))


def update_cost(cfg, obs_size: int, action_size: int, n_expert: int, mlp_flops) -> tuple[float, float]:
    """TDIL's per-update cost beyond SAC's (tdil_jax/run/cpu_note.py's model): MLP FLOPs of the
    expert-critic step, the D step on 3B pairs and the BC step (forward + backward = 3x
    forward), and the (s', s_e) pairs of R_TDIL: 2B x N per batch, or, amortised, one
    inserted transition's N per env step plus the periodic whole-buffer relabel."""
    B = cfg.batch_size
    fa = mlp_flops(obs_size, cfg.hidden_sizes, 2 * action_size)
    fc = 2 * mlp_flops(obs_size + action_size, cfg.hidden_sizes, 1)
    fd = mlp_flops(2 * obs_size, cfg.disc_hidden_sizes, 1)
    mlp = (B * (3 * fc + fa + fc) if cfg.expert_critic_step else 0) + 3 * B * 3 * fd
    mlp += B * 3 * fa if cfg.effective_bc_weight > 0 else 0
    if cfg.relabel_every <= 0:
        return mlp, 2 * B * n_expert
    pairs = cfg.num_envs * n_expert / cfg.updates_per_iteration
    every = cfg.relabel_every * cfg.num_envs                    # env steps between relabels
    rows = sum(min(at, cfg.buffer_size) + n_expert for at in range(cfg.warmup_steps, cfg.total_env_steps, every))
    return mlp, pairs + rows * n_expert / max(cfg.total_updates, 1)


algorithms.register(algorithms.Algorithm(
    "tdil", make_tdil_trainer, learner="tdil", rebuild=selected_disc, scorer=blind_scorer,
    trains_gail=lambda cfg: cfg.effective_beta > 0, update_cost=update_cost,
    plot_keys=("eval/tdil_return", "eval/relative_reward", ("td/acc_pos", "td/acc_easy", "td/acc_hard")),
    progress=(("pos", "td/acc_pos"), ("easy", "td/acc_easy"), ("hard", "td/acc_hard")),
    variants=VARIANTS, reward_path=True))
