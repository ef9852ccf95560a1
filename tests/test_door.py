"""The Adroit door on MJX against MuJoCo's C physics and Gymnasium-Robotics' own task code.

gymnasium-robotics is in the `test` extra: the env needs its model files, so without it these
tests fail (with the install hint); they do not skip. One MJX step is compiled per module.
"""

import importlib.util

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from tdil_jax.config import ConfigError, make_config
from tdil_jax.envs import EnvUnavailableError, make_env
from tdil_jax.envs import door as door_lib

from conftest import FAST_COMPILE



def gym_door(model=None):
    """Gymnasium-Robotics' AdroitHandDoorEnv; with `model`, its own code on that model (C physics)."""
    from gymnasium_robotics.envs.adroit_hand.adroit_door import AdroitHandDoorEnv

    g = AdroitHandDoorEnv()
    if model is not None:
        g.model, g.data = model, mujoco.MjData(model)
    return g


@pytest.fixture(scope="module")
def env():
    return make_env("door")


@pytest.fixture(scope="module")
def compiled(env):
    """(reset, step) of one env, compiled once for the module."""
    key = jax.random.PRNGKey(0)
    reset = jax.jit(env.reset).lower(key).compile(FAST_COMPILE)
    step = jax.jit(env.step).lower(reset(key), jnp.zeros((env.action_size,))).compile(FAST_COMPILE)
    return reset, step


def test_model_differs_from_gymnasiums_only_as_documented():
    """The three MJX changes of docs/DOOR.md and nothing else: every other model array equal."""
    ours, changed = door_lib.door_model()
    theirs = gym_door().model  # after its __init__ (actuator gains)
    assert len(changed) == 5 and sorted(changed)[-1].startswith("latch")
    cyl = np.nonzero(theirs.geom_type != ours.geom_type)[0]
    assert len(cyl) == 5
    assert (theirs.geom_type[cyl] == mujoco.mjtGeom.mjGEOM_CYLINDER).all()
    assert (ours.geom_type[cyl] == mujoco.mjtGeom.mjGEOM_CAPSULE).all()
    assert ((theirs.geom_contype[cyl] | theirs.geom_conaffinity[cyl]) > 0).all()
    r, half = theirs.geom_size[cyl, 0], theirs.geom_size[cyl, 1]
    np.testing.assert_allclose(ours.geom_size[cyl, 0], r)
    np.testing.assert_allclose(ours.geom_size[cyl, 1] + r, half)  # same overall length
    assert (theirs.geom_margin == 0.0005).all() and (ours.geom_margin == 0).all()
    assert (theirs.opt.noslip_iterations, ours.opt.noslip_iterations) == (20, 0)
    differ = set()
    for name in dir(theirs):
        a = getattr(theirs, name, None)
        if isinstance(a, np.ndarray) and not np.array_equal(a, getattr(ours, name)):
            differ.add(name)
    # derived by the compiler: a geom's bounding radius, a body's largest geom margin, and the
    # door hinge's characteristic length (from the door's geoms; MJX does not use it)
    assert differ == {"geom_type", "geom_size", "geom_margin", "geom_rbound", "body_margin", "dof_length"}
    assert set(np.nonzero(theirs.geom_rbound != ours.geom_rbound)[0]) <= set(cyl)
    hinge = theirs.jnt_dofadr[mujoco.mj_name2id(theirs, mujoco.mjtObj.mjOBJ_JOINT, "door_hinge")]
    assert list(np.nonzero(theirs.dof_length != ours.dof_length)[0]) == [hinge]


def test_task_functions_match_gymnasium_on_recorded_states(env):
    """obs, dense reward and success from our functions = Gymnasium's, on states recorded from its
    own env (unmodified model) across every reward branch (hinge below 0.2 to fully open)."""
    g = gym_door()
    g.reset(seed=1)
    rng = np.random.default_rng(1)
    hinge_adr = g.model.jnt_qposadr[mujoco.mj_name2id(g.model, mujoco.mjtObj.mjOBJ_JOINT, "door_hinge")]
    recorded = []
    for hinge in (0.0, 0.1, 0.3, 0.9, 1.1, 1.3, 1.4, 1.5, 1.57):
        start = g.get_env_state()
        qpos = rng.uniform(-0.3, 0.3, g.model.nq)
        qpos[hinge_adr] = hinge
        g.set_env_state(dict(qpos=qpos, qvel=rng.normal(0, 0.5, g.model.nv), door_body_pos=start["door_body_pos"]))
        for _ in range(2):
            obs, reward, _, _, info = g.step(rng.uniform(-1, 1, 28))
            recorded.append((obs, reward, info["success"], g.data.qpos[hinge_adr]))
            o, r, s = env.outcome(g.data)
            np.testing.assert_allclose(np.asarray(o), obs, rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(float(r), reward, rtol=1e-6, atol=1e-5)
            assert bool(s) == bool(info["success"])
    hinges = np.array([h for *_, h in recorded])
    for lo, hi in ((-1, 0.2), (0.2, 1.0), (1.0, 1.35), (1.35, 2)):  # every branch was exercised
        assert ((hinges > lo) & (hinges <= hi)).any(), (lo, hi, hinges)
    assert any(s for _, _, s, _ in recorded) and not all(s for _, _, s, _ in recorded)


def test_mjx_matches_c_physics_over_20_steps(env, compiled):
    """Same modified model, same start (our reset's door position) and actions: MJX (float32)
    and MuJoCo's C physics (float64) run through Gymnasium's own step code agree on obs and
    reward at every one of 20 steps, arm and wrist driven over their whole range.

    Tolerance 3e-4 (obs in rad and m; reward): without contacts MJX in float64 matches C to
    ~1e-9 (measured); in float32 the rounding in the stiff constraints (the coupled finger
    joints' tendons have ranges of +-1 mm) moves joint angles by up to ~6e-5 over 20 steps
    (measured over 8 action seeds). The fingers stay near their open pose and the hand off the
    door and table: there MJX's contacts differ from C's (docs/DOOR.md, bench/door_mjx_vs_c.py)."""
    reset, step = compiled
    state = reset(jax.random.PRNGKey(3))
    g = gym_door(door_lib.door_model()[0])
    g.reset(seed=0)
    g.set_env_state(dict(qpos=np.asarray(state.pipeline_state.qpos, np.float64),
                         qvel=np.asarray(state.pipeline_state.qvel, np.float64),
                         door_body_pos=np.asarray(state.info["door_pos"], np.float64)))
    np.testing.assert_allclose(np.asarray(state.obs), g._get_obs(), atol=1e-6)
    lo, hi = g.model.actuator_ctrlrange.T
    open_hand = np.clip(-(lo + hi) / (hi - lo), -1, 1)  # the action whose targets are all 0
    rng = np.random.default_rng(0)
    actions = np.clip(open_hand + rng.uniform(-0.15, 0.15, (20, 28)), -1, 1).astype(np.float32)
    actions[:, 1:6] = rng.uniform(-1, 1, (20, 5))  # arm rotations and wrist: anywhere
    actions[:, 0] = rng.uniform(-1, 0, 20)  # arm slide: up to the middle of its range
    worst = 0.0
    for a in actions:
        state = step(state, jnp.asarray(a))
        obs, reward, _, _, info = g.step(a.astype(np.float64))
        assert g.data.ncon == 0, "a contact: this test means to compare contact-free motion"
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=3e-4)
        np.testing.assert_allclose(float(state.reward), reward, atol=3e-4)
        assert float(state.metrics["success"]) == float(info["success"])
        worst = max(worst, float(np.abs(np.asarray(state.obs) - obs).max()))
    assert worst > 1e-6  # the two simulators really ran separately (float32 vs float64)
    assert np.abs(obs[:5]).max() > 0.1  # the arm and wrist really moved


def test_reset_and_sizes(env, compiled):
    reset, _ = compiled
    states = [reset(jax.random.PRNGKey(i)) for i in range(4)]
    doors = np.stack([np.asarray(s.info["door_pos"]) for s in states])
    assert ((doors >= door_lib.DOOR_LOW) & (doors <= door_lib.DOOR_HIGH)).all()
    assert len({tuple(d) for d in doors}) == 4
    assert states[0].obs.shape == (39,) and env.action_size == 28
    assert float(states[0].metrics["success"]) == 0.0 and float(states[0].done) == 0.0
    np.testing.assert_allclose(np.asarray(states[0].pipeline_state.qpos), 0.0)


def test_preset_and_eval_random_steps_validation():
    cfg = make_config("door")
    assert (cfg.episode_length, cfg.eval_random_steps, cfg.total_env_steps) == (200, 5, 1_000_000)
    assert make_config("hopper").eval_random_steps == 0
    for bad in ({"eval_random_steps": -1}, {"eval_random_steps": 200}, {"episode_length": 5},
                {"eval_random_steps": 2.5}):
        with pytest.raises(ConfigError, match="eval_random_steps"):
            make_config("door", bad)


def test_missing_gymnasium_robotics_fails_clearly(monkeypatch, tmp_path, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "gymnasium_robotics" else real(name, *a))
    with pytest.raises(EnvUnavailableError, match=r"pip install 'tdil_jax\[adroit\]'"):
        make_env("door")
    from tdil_jax import expert

    out = tmp_path / "run"
    assert expert.main(["--env", "door", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gymnasium-robotics" in err[0] and not out.exists()


def test_a_recorded_episode_keeps_its_door_position_and_replays_from_it(env, compiled, tmp_path):
    """The door's position is drawn at reset and is not in (qpos, qvel): a demo records it as
    `init_task`, and `rollout.start_state` puts the door back there, so the recorded steps
    re-simulate; started at the model's default door instead, the observation differs."""
    from tdil_jax import demos
    from tdil_jax.agent import rollout

    reset, step = compiled
    state = reset(jax.random.PRNGKey(7))
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (3, env.action_size)).astype(np.float32)
    obs, nxt, rew = [], [], []
    s = state
    for a in actions:
        obs.append(np.asarray(s.obs))
        s = step(s, jnp.asarray(a))
        nxt.append(np.asarray(s.obs))
        rew.append(float(s.reward))
    ep = {"obs": np.stack(obs), "action": actions, "reward": np.asarray(rew, np.float32),
          "next_obs": np.stack(nxt), "terminated": np.zeros(3, bool), "truncated": np.array([0, 0, 1], bool),
          "init_qpos": np.asarray(state.pipeline_state.qpos), "init_qvel": np.asarray(state.pipeline_state.qvel),
          "init_task": np.asarray(rollout.task_params(env, state))}
    path, _ = demos.save(tmp_path / "door_demo", [ep], {"env": "door"})
    e = demos.load(path, env="door").episode(0)
    np.testing.assert_array_equal(e["init_task"], np.asarray(state.info["door_pos"]))
    args = (jnp.asarray(e["init_qpos"]), jnp.asarray(e["init_qvel"]), jnp.asarray(e["init_task"]))
    start = jax.jit(lambda q, qd, task: rollout.start_state(env, q, qd, task)).lower(*args).compile(FAST_COMPILE)
    s = start(*args)
    np.testing.assert_allclose(np.asarray(s.obs), e["obs"][0], atol=1e-6)
    for a, want in zip(e["action"], e["next_obs"]):
        s = step(s, jnp.asarray(a))
        np.testing.assert_allclose(np.asarray(s.obs), want, atol=1e-5)
    default = start(*args[:2], env.sys.body_pos[env._frame])  # the XML's door position
    assert np.abs(np.asarray(default.obs) - e["obs"][0]).max() > 1e-3
