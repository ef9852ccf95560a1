"""Off-policy GAIL with SAC as the learner (in the manner of DAC, Kostrikov et al. 2019).

Choices, the usual ones for an off-policy GAIL:
  * the discriminator D(s, a) separates demo pairs (label 1) from replay-buffer pairs
    (label 0) with the BCE of `discriminator.gail_loss`, one step per SAC update, no
    gradient penalty and no absorbing-state wrapper (hopper and walker2d do not terminate);
  * rewards are not stored: every SAC batch is relabelled with the current D as
    r(s, a) = -log(1 - D(s, a)) = softplus(logit), positive and unbounded above;
  * SAC then updates as usual on the relabelled batch (no BC, no expert critic step).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tdil_jax.config import algorithms
from tdil_jax.agent import buffer as buffer_lib
from tdil_jax.agent import discriminator as disc_lib
from tdil_jax.agent.networks import PairDiscriminator
from tdil_jax.config.hparams import opt_state_of
from tdil_jax.agent.sac import adam, grad_step
from tdil_jax.agent.trainer import Trainer, UpdateCarry, build_trainer, make_base
from tdil_jax.envs.types import ExpertData, expert_data, sample_expert


@struct.dataclass
class GAILState:
    gail_params: Any
    gail_opt_state: Any = opt_state_of("gail_lr")
    expert: ExpertData


def gail_reward(logit):
    """r = -log(1 - sigmoid(logit)), computed stably as softplus(logit)."""
    return jax.nn.softplus(logit)


def make_gail_trainer(cfg, demo, env=None) -> Trainer:
    env, benv, sac = make_base(cfg, env)
    net = PairDiscriminator(tuple(cfg.disc_hidden_sizes))
    opt = adam(cfg.gail_lr)
    expert0 = expert_data(demo)
    B = cfg.batch_size

    def init_extra(key):
        params = net.init(key, jnp.zeros((1, benv.obs_size)), jnp.zeros((1, benv.action_size)))
        return GAILState(gail_params=params, gail_opt_state=opt.init(params), expert=expert0)

    def update(c: UpdateCarry, k):
        g, buf = c.extra, c.buffer
        k_dagent, k_dexpert, k_batch, k_sac = jax.random.split(k, 4)
        agent, expert = buffer_lib.sample(buf, k_dagent, B), sample_expert(g.expert, k_dexpert, B)

        def loss(p):
            return disc_lib.gail_loss(net.apply, p, expert.obs, expert.action, agent.obs, agent.action)

        params, opt_state, _, m_d = grad_step(loss, g.gail_params, g.gail_opt_state, opt)
        g = g.replace(gail_params=params, gail_opt_state=opt_state)
        batch = buffer_lib.sample(buf, k_batch, B)
        reward = gail_reward(net.apply(params, batch.obs, batch.action))
        sac_state, m = sac.update(c.sac, batch.replace(reward=reward), k_sac, c.hparams)
        return c._replace(sac=sac_state, extra=g), {**m, **m_d, "reward/agent": jnp.mean(reward)}

    return build_trainer(cfg, env, benv, sac, update, "gail", init_extra=init_extra)


algorithms.register(algorithms.Algorithm("gail", make_gail_trainer, learner="gail", plot_keys=("reward/agent", "gail/acc"),
                                         trains_gail=lambda cfg: True))
