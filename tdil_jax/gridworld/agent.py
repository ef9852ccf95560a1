"""The grid world's trainer: discrete SAC on the paper's reward choices (§3, Fig. 1-2).

The rewards are R_IRL = D_gail(s, a), R_L2(s') (geometric), R_TDIL(s') = sum_j D_hat(s', s^e_j)
(Eq. 7) and the multi-step R_tot (appendix A5), with or without BC, weighted per method by
`hparams` (`config.METHODS`). `make_trainer` builds `init`, `prefill` and `train_chunk` (a
`lax.scan` of `train_step`, docs/DESIGN.md §7 order) from the losses of `losses.py` and the
library's discriminator losses and rewards; `runner.train_methods` vmaps them over methods x
seeds. The iteration, and the settings that differ from docs/DESIGN.md with the measurements
behind them: docs/GRIDWORLD.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.agent import discriminator as disc_lib
from tdil_jax.agent import rewards as rewards_lib
from tdil_jax.gridworld import layout
from tdil_jax.gridworld.config import AgentConfig
from tdil_jax.gridworld.env import GridWorld
from tdil_jax.gridworld.layout import NUM_ACTIONS, GridConfig
from tdil_jax.gridworld.losses import make_losses
from tdil_jax.gridworld.networks import CellMLP, TwinQ, multistep_network
from tdil_jax.gridworld.state import (DiscState, GridTrainer, GridTrainState, compact, expand,
                                      expert_on_device)
from tdil_jax.agent.networks import PairDiscriminator
from tdil_jax.agent.sac import SACState, adam, grad_step


def l2_reward_map(env: GridWorld) -> jax.Array:
    """R_L2 per cell: minus the Euclidean distance to the nearest expert state, [C]."""
    demo = env.expert_demo()
    expert_xy = env.xy_np[np.unique(np.concatenate([demo.cells, demo.next_cells]))]
    d = np.linalg.norm(env.xy_np[:, None, :] - expert_xy[None, :, :], axis=-1)
    return jnp.asarray(-d.min(axis=1), jnp.float32)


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
                              buffer=buffer_lib.init(cfg.buffer_size, 1, 1, E),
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
    exact = {k: jnp.asarray(layout.reachability_within(grid_cfg, k)[:, np.asarray(expert.next_cell)]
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
                pb = buffer_lib.sample_k_step(buf, kk, B, k)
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

        # 5. actor (soft policy improvement x sac_weight + BC x bc_weight) on the current
        #    critic, then alpha (docs/DESIGN.md §7 steps 4 and 7, in one actor step)
        bi = jax.random.randint(k_actor_batch, (B,), 0, expert.obs.shape[0])
        a_params, a_opt, _, m_a = grad_step(
            losses.actor_loss, sac.actor_params, sac.actor_opt_state, actor_opt, sac.critic_params,
            jnp.exp(sac.log_alpha), ab.obs, expert.obs[bi], expert.action[bi], hp["sac_weight"], hp["bc_weight"])
        log_alpha, al_opt, _, _ = grad_step(losses.alpha_loss, sac.log_alpha, sac.alpha_opt_state, opt,
                                            m_a["entropy"])
        sac = sac.replace(actor_params=a_params, actor_opt_state=a_opt, log_alpha=log_alpha,
                          alpha_opt_state=al_opt)

        # 6. critic on the agent batch, then on the expert batch, with the new actor and alpha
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
