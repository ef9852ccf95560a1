"""The levers beyond the paper (issue 28): each does what it says, in one compiled program
with the rest. Off, the program is the paper's bit for bit (tests/test_reference_streams.py
pins that: its configs have every lever off)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax.run import batching, sweep_spec
from tdil_jax import demos
from tdil_jax.config import ConfigError
from tdil_jax.agent.tdil import make_tdil_trainer

from conftest import tiny_tdil


@pytest.fixture(scope="module")
def lever_runs(point_demo_path):
    """One chunk of 2 runs in one program: every lever on in run 1, off (switch values 0 / -1)
    in run 0, BC inside the actor step in both."""
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    cfg = tiny_tdil(bc_in_actor=True, fixed_alpha=0.05, relative_reward=1.0, q_norm=2.5, q_start=1e9)
    bt = batching.make_batched(make_tdil_trainer(cfg, demo), 2)
    states = bt.prefill(bt.init(batching.seed_keys([0, 0])))
    for field, values in (("fixed_alpha", [-1.0, 0.05]), ("relative_reward", [0.0, 1.0]), ("q_norm", [0.0, 2.5]),
                          ("q_start", [0.0, 1e9])):
        states = sweep_spec.apply_sweep(states, field, values)
    states, m = bt.train_chunk(states)
    return cfg, jax.device_get(m)


def test_levers_act_per_run_in_one_program(lever_runs):
    _, m = lever_runs
    alpha, r_exp = np.asarray(m["alpha"]), np.asarray(m["reward/expert"])   # [runs, iterations]
    np.testing.assert_allclose(alpha[1], 0.05, rtol=1e-6)                   # fixed alpha
    assert not np.allclose(alpha[0], 0.05)                                   # learned alpha
    np.testing.assert_allclose(r_exp[1], 1.0, rtol=1e-5)   # relative reward: the expert batch's mean is 1
    assert not np.allclose(r_exp[0], 1.0)                                   # the raw sum
    assert np.all(np.isfinite(m["bc_mse"])) and "bc_mse" in m                # BC inside the actor step
    assert np.all(np.isfinite(m["actor_loss"]))
    q_on = np.asarray(m["actor_q_on"])
    assert np.all(q_on[0] == 1.0) and np.all(q_on[1] == 0.0)               # the q_start gate


def test_q_start_gate_freezes_the_temperature_and_leaves_bc_alone():
    """Gated (q_start): the actor step moves neither alpha nor its optimiser, nor the actor
    unless BC is inside the step, where it is BC's step alone; open, it is SAC's actor step."""
    from tdil_jax.agent import levers
    from tdil_jax.agent.sac import SAC

    sac = SAC(tiny_tdil(), 2, 2)
    s = sac.init(jax.random.PRNGKey(0))
    obs, key = jax.random.normal(jax.random.PRNGKey(2), (8, 2)), jax.random.PRNGKey(3)
    bc = (obs, jnp.tanh(obs), jnp.float32(1.0))
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                                  jax.tree_util.tree_leaves(b)))
    shut, _ = levers.actor_alpha_step(sac, s, obs, key, None, gate=jnp.float32(0.0))
    assert same(shut, s)
    shut_bc, m = levers.actor_alpha_step(sac, s, obs, key, None, bc=bc, gate=jnp.float32(0.0))
    assert same((shut_bc.log_alpha, shut_bc.alpha_opt_state), (s.log_alpha, s.alpha_opt_state))
    bc_only, _, _ = sac.actor_step(s, sac.bc_loss, *bc)
    assert same((shut_bc.actor_params, shut_bc.actor_opt_state), (bc_only.actor_params, bc_only.actor_opt_state))
    assert not same(shut_bc.actor_params, s.actor_params) and "bc_mse" in m
    opened, _ = levers.actor_alpha_step(sac, s, obs, key, None, gate=jnp.float32(1.0))
    plain, _ = sac.actor_alpha_step(s, obs, key)
    for a, b in zip(jax.tree_util.tree_leaves(opened), jax.tree_util.tree_leaves(plain)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_q_start_entropy_holds_the_entropy_at_the_target_while_gated():
    """q_start_entropy: gated steps move the actor's entropy to SAC's target (alpha and its
    optimiser frozen as before); open, the step is SAC's own whatever the switch."""
    from tdil_jax.agent import levers
    from tdil_jax.agent.sac import SAC

    sac = SAC(tiny_tdil(), 2, 2)
    s = sac.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(2), (64, 2))
    step = jax.jit(lambda s, k, g: levers.actor_alpha_step(sac, s, obs, k, None, gate=g, hold=(sac.target_entropy, jnp.float32(1.0))))
    gap = lambda m: abs(float(m["entropy"]) - sac.target_entropy)
    _, m0 = step(s, jax.random.PRNGKey(3), jnp.float32(0.0))
    t = s
    for i in range(600):
        t, m = step(t, jax.random.PRNGKey(10 + i), jnp.float32(0.0))
    assert gap(m) < 0.25 * gap(m0) and gap(m0) > 0.5
    assert float(t.log_alpha) == float(s.log_alpha)
    off, _ = levers.actor_alpha_step(sac, s, obs, jax.random.PRNGKey(3), None, gate=jnp.float32(0.0),
                                     hold=(sac.target_entropy, jnp.float32(0.0)))
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(off), jax.tree_util.tree_leaves(s)))
    opened, _ = step(s, jax.random.PRNGKey(3), jnp.float32(1.0))
    plain, _ = sac.actor_alpha_step(s, obs, jax.random.PRNGKey(3))
    for a, b in zip(jax.tree_util.tree_leaves(opened), jax.tree_util.tree_leaves(plain)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    with pytest.raises(ConfigError, match="q_start_entropy"):
        tiny_tdil(q_start_entropy=1.0)


def test_q_start_keeps_alpha_at_its_initial_value_while_gated(point_demo_path):
    """The repaired warm start in a TDIL+BC program: while gated, alpha stays at init_alpha
    (before the repair it fell by the learning rate every update, to ~0 by the gate's end)."""
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    tr = make_tdil_trainer(tiny_tdil(q_start=1e9), demo)
    _, m = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(0))))
    assert float(m["alpha"]) == 1.0 and float(m["actor_q_on"]) == 0.0


def test_actor_out_scale_and_bc_own_optimizer(point_demo_path):
    """actor_out_scale shrinks only the actor's output kernel at init; bc_own_optimizer gives
    step 7 an Adam state of its own, and the actor's optimiser then counts only step 4."""
    from tdil_jax.agent.sac import SAC

    p1 = SAC(tiny_tdil(), 2, 2).init(jax.random.PRNGKey(0)).actor_params["params"]["MLP_0"]
    p2 = SAC(tiny_tdil(actor_out_scale=0.01), 2, 2).init(jax.random.PRNGKey(0)).actor_params["params"]["MLP_0"]
    last = sorted(p1)[-1]
    np.testing.assert_allclose(p2[last]["kernel"], 0.01 * p1[last]["kernel"], rtol=1e-6)
    assert all(np.array_equal(p1[k]["kernel"], p2[k]["kernel"]) for k in p1 if k != last)
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    tr = make_tdil_trainer(tiny_tdil(bc_own_optimizer=True), demo)
    s0 = tr.prefill(tr.init(jax.random.PRNGKey(0)))
    g0 = int(s0.grad_steps)          # read before the chunk donates s0
    s1, m = tr.train_chunk(s0)
    updates = int(s1.grad_steps) - g0
    assert int(s1.extra.bc_opt_state.inner_state[0].count) == updates   # Adam's step counter
    assert int(s1.sac.actor_opt_state.inner_state[0].count) == updates  # step 4 alone, not 2 x updates
    assert np.isfinite(float(m["bc_mse"]))
    with pytest.raises(ConfigError, match="bc_own_optimizer"):
        tiny_tdil(algo="bc", bc_own_optimizer=True)


def test_lever_values_are_validated():
    for kw, msg in ((dict(q_norm=-1.0), "q_norm"), (dict(relative_reward=-0.5), "relative_reward"),
                    (dict(fixed_alpha=0.0), "fixed_alpha"), (dict(q_start=-1.0), "q_start")):
        with pytest.raises(ConfigError, match=msg):
            tiny_tdil(**kw)


def test_critic_layer_norm(point_demo_path):
    """critic_layer_norm puts a LayerNorm in each critic hidden layer (the actor's tree is
    untouched), and a TDIL+BC chunk trains with it."""
    from tdil_jax.agent.sac import SAC

    plain = SAC(tiny_tdil(), 2, 2).init(jax.random.PRNGKey(0))
    ln = SAC(tiny_tdil(critic_layer_norm=True), 2, 2).init(jax.random.PRNGKey(0))
    names = lambda p: {"/".join(str(getattr(k, "key", k)) for k in path)
                       for path, _ in jax.tree_util.tree_flatten_with_path(p)[0]}
    added = names(ln.critic_params) - names(plain.critic_params)
    assert added and all("LayerNorm_" in n for n in added)
    assert names(plain.critic_params) <= names(ln.critic_params)
    assert names(ln.actor_params) == names(plain.actor_params)
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    tr = make_tdil_trainer(tiny_tdil(critic_layer_norm=True), demo)
    _, m = tr.train_chunk(tr.prefill(tr.init(jax.random.PRNGKey(0))))
    assert np.isfinite(float(m["critic_loss"])) and np.isfinite(float(m["q"]))


def test_actor_states_expert_takes_the_actor_step_on_the_demo_batch(point_demo_path, monkeypatch):
    """actor_states=expert: step 4's actor + alpha step gets the demo batch's states (the very
    array step 6's expert critic step sees); the default gets the replay batch's. Checked at
    trace time, by identity of the arrays the step is handed."""
    from tdil_jax.agent import levers, tdil as tdil_mod
    from tdil_jax.agent import buffer as buffer_lib

    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    seen = {}
    real_step, real_batch, real_sample = levers.actor_alpha_step, tdil_mod.expert_batch, buffer_lib.sample

    def step(sac, s, obs, key, weights, **kw):
        seen["obs"], seen["weights"] = obs, weights
        return real_step(sac, s, obs, key, weights, **kw)

    def batch(*a):
        seen["expert"] = out = real_batch(*a)
        return out

    def sample(*a):
        seen.setdefault("agent", []).append(out := real_sample(*a))
        return out

    monkeypatch.setattr(levers, "actor_alpha_step", step)
    monkeypatch.setattr(tdil_mod, "expert_batch", batch)
    monkeypatch.setattr(buffer_lib, "sample", sample)
    for states in ("agent", "expert"):
        seen.clear()
        tr = make_tdil_trainer(tiny_tdil(actor_states=states), demo)
        jax.eval_shape(tr.train_chunk, jax.eval_shape(tr.init, jax.random.PRNGKey(0)))
        if states == "expert":
            assert seen["obs"] is seen["expert"].obs
        else:
            assert seen["obs"] is not seen["expert"].obs
            assert any(seen["obs"] is b.obs for b in seen["agent"])
    with pytest.raises(ConfigError, match="actor_states"):
        tiny_tdil(actor_states="demo")


def test_critic_entropy_false_takes_the_entropy_term_out_of_both_critic_targets(point_demo_path, monkeypatch):
    """critic_entropy=false: steps 5 and 6 (agent and expert critic steps) get a temperature of
    exactly 0 for their target, r + gamma Q'; the default hands them SAC's own (None) or the
    learner's. Checked at trace time on the temperature each critic step is handed."""
    from tdil_jax.agent import sac as sac_mod

    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    seen = []
    real = sac_mod.SAC.critic_step

    def critic_step(self, sac, batch, key, hp, reward=None, alpha=None):
        seen.append(alpha)
        return real(self, sac, batch, key, hp, reward=reward, alpha=alpha)

    monkeypatch.setattr(sac_mod.SAC, "critic_step", critic_step)
    for on in (True, False):
        seen.clear()
        tr = make_tdil_trainer(tiny_tdil(critic_entropy=on), demo)
        jax.eval_shape(tr.train_chunk, jax.eval_shape(tr.init, jax.random.PRNGKey(0)))
        assert len(seen) >= 2                       # the agent's and the expert's critic steps
        if on:
            assert all(a is None for a in seen)
        else:
            assert all(isinstance(a, float) and a == 0.0 for a in seen)   # a constant, not a tracer
    with pytest.raises(ConfigError, match="critic_entropy"):
        tiny_tdil(critic_entropy=False, algo="gail")


def test_q_norm_scope_q_scales_the_q_term_only():
    """q_norm_scope=loss (TD3+BC's form) scales the whole L_pi by c / mean|Q|; =q scales the Q term
    alone, so alpha keeps its weight against the entropy when Q is large."""
    from tdil_jax.agent import levers
    from tdil_jax.agent.sac import SAC

    sac = SAC(tiny_tdil(), 2, 2)
    s = sac.init(jax.random.PRNGKey(0))
    obs, key, w = jax.random.normal(jax.random.PRNGKey(2), (8, 2)), jax.random.PRNGKey(3), jnp.ones(8)
    alpha, c = jnp.float32(0.7), jnp.float32(2.5)
    logp, q, _ = sac.actor_terms(s.actor_params, s.critic_params, obs, key)
    scale = c / jnp.mean(jnp.abs(q))
    whole, _ = levers.actor_loss(sac, s.actor_params, s.critic_params, alpha, obs, key, w, q_norm=c)
    q_only, _ = levers.actor_loss(sac, s.actor_params, s.critic_params, alpha, obs, key, w, q_norm=c, q_only=True)
    np.testing.assert_allclose(whole, jnp.mean(alpha * logp - q) * scale, rtol=1e-5)
    np.testing.assert_allclose(q_only, jnp.mean(alpha * logp - scale * q), rtol=1e-5)
    assert abs(float(whole) - float(q_only)) > 1e-3
    off, _ = levers.actor_loss(sac, s.actor_params, s.critic_params, alpha, obs, key, w, q_norm=jnp.float32(0.0),
                               q_only=True)                                   # c = 0: the paper's loss
    np.testing.assert_allclose(off, jnp.mean(alpha * logp - q), rtol=1e-5)
    for kw in (dict(q_norm_scope="Q"), dict(q_norm_scope="q", algo="gail")):
        with pytest.raises(ConfigError, match="q_norm_scope"):
            tiny_tdil(**kw)


def test_q_norm_scope_reaches_the_actor_step(point_demo_path, monkeypatch):
    """The trainer hands q_norm_scope to step 4 (checked at trace time)."""
    from tdil_jax.agent import levers

    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    seen, real = [], levers.actor_alpha_step

    def actor_alpha_step(*a, q_only=False, **kw):
        seen.append(q_only)
        return real(*a, q_only=q_only, **kw)

    monkeypatch.setattr(levers, "actor_alpha_step", actor_alpha_step)
    for scope in ("loss", "q"):
        seen.clear()
        tr = make_tdil_trainer(tiny_tdil(q_norm=2.5, q_norm_scope=scope), demo)
        jax.eval_shape(tr.train_chunk, jax.eval_shape(tr.init, jax.random.PRNGKey(0)))
        assert seen and all(s is (scope == "q") for s in seen)
