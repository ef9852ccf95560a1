"""Adroit Hand Door (Gymnasium-Robotics `AdroitHandDoor-v1`, the paper's appendix task) on MJX.

A 24-DoF Shadow hand on a 4-DoF arm must undo a latch and swing a door open. The task is the
Gymnasium-Robotics one, re-written for JAX from its definitions: 28 actions in [-1, 1] mapped
onto each actuator's `ctrlrange` (absolute joint-position targets), 5 physics steps of 2 ms per
env step, 39 observations, the dense reward, `success` = door hinge angle >= 1.35 rad, and a
door frame placed uniformly at random at reset. Episodes last 200 steps (the config preset;
the env itself never terminates).

The model is the package's own `adroit_door.xml` (optional extra `tdil_jax[adroit]`, used for
its files only), changed in three ways so that MJX steps it and means the same model as
MuJoCo's C physics does (docs/DOOR.md says why and how much):
  * the five colliding cylinders (two frame posts, two door edges, the latch shaft) become
    capsules of the same radius and the same overall length (MJX has no cylinder-box
    collisions);
  * `noslip_iterations` 20 -> 0 (MJX has no noslip solver and ignores the option);
  * geom `margin` 0.0005 -> 0 (MJX's capsule-box and box-box collisions ignore margins and
    report a contact only once the geoms overlap).

The door position is a model parameter (`body_pos` of the `frame` body) that Gymnasium rewrites
at every reset; here it lives in `state.info["door_pos"]` and each step uses a model with that
`body_pos`. The per-step success signal is `state.metrics["success"]` (1.0 or 0.0).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import PipelineEnv, State

ASSET = ("envs", "assets", "adroit_hand", "adroit_door.xml")
FRAME_SKIP = 5                       # physics steps per env step (Gymnasium's frame_skip)
DOOR_LOW = (-0.3, 0.25, 0.252)       # reset range of the door frame's position (x, y, z)
DOOR_HIGH = (-0.2, 0.35, 0.35)
OPEN_TARGET = 1.57                   # hinge angle the dense reward pulls towards (rad)
SUCCESS_ANGLE = 1.35                 # success: hinge angle >= this (rad)
# Gymnasium's actuator gains (set in its __init__): wrist kp = 10, fingers kp = 1.
_GAINS = ((("A_WRJ1", "A_WRJ0"), 10.0), (("A_FFJ3", "A_THJ0"), 1.0))
# Joints whose angles are observed, in order (all but the arm slide ARTz, the hinge, the latch).
_HAND_JOINTS = ("ARRx", "ARRy", "ARRz", "WRJ1", "WRJ0") + tuple(
    f"{f}J{i}" for f, top in (("FF", 3), ("MF", 3), ("RF", 3), ("LF", 4), ("TH", 4))
    for i in range(top, -1, -1))


class EnvUnavailableError(ValueError):
    """A known environment whose optional dependency is not installed; the message says how."""


def asset_path() -> Path:
    """`adroit_door.xml` of the installed gymnasium-robotics (found without importing it)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    path = None if spec is None else Path(list(spec.submodule_search_locations)[0]).joinpath(*ASSET)
    if path is None or not path.is_file():
        raise EnvUnavailableError(
            "environment 'door' needs the Adroit model files of gymnasium-robotics, which is not "
            "installed: pip install 'tdil_jax[adroit]' (or pip install gymnasium-robotics)")
    return path


def door_model(path: str | Path | None = None):
    """The MuJoCo model of the task: Gymnasium's XML and actuator gains, with the MJX changes.

    Returns (mujoco.MjModel, names of the geoms changed from cylinder to capsule)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(path or asset_path()))
    changed = []
    for g in spec.geoms:
        g.margin = 0.0
        if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER and (g.contype or g.conaffinity):
            radius, half = float(g.size[0]), float(g.size[1])
            g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
            g.size = [radius, half - radius, 0.0]  # a capsule's half-length excludes its caps
            changed.append(g.name or f"{g.parent.name}@{np.round(g.pos, 3).tolist()}")
    spec.option.noslip_iterations = 0
    model = spec.compile()
    for (first, last), kp in _GAINS:
        lo, hi = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in (first, last))
        model.actuator_gainprm[lo:hi + 1, :3] = (kp, 0.0, 0.0)
        model.actuator_biasprm[lo:hi + 1, :3] = (0.0, -kp, 0.0)
    return model, changed


def door_obs(qpos: jax.Array, hand_idx, hinge_idx: int, latch_idx: int, palm: jax.Array,
             handle: jax.Array) -> jax.Array:
    """The 39 observations: 27 hand/arm angles, latch, hinge, palm, handle, palm - handle, open flag."""
    hinge = qpos[hinge_idx]
    is_open = jnp.where(hinge > 1.0, 1.0, -1.0)
    return jnp.concatenate([qpos[hand_idx], qpos[latch_idx, None], hinge[None], palm, handle,
                            palm - handle, is_open[None]]).astype(jnp.float32)


def door_reward(hinge: jax.Array, palm: jax.Array, handle: jax.Array, qvel: jax.Array) -> jax.Array:
    """AdroitHandDoor-v1's dense reward, term for term.

    Note its hand-to-handle term is +0.1 * distance: the sign that Gymnasium-Robotics v1 has
    carried since 1.2.1 (fixed only in the v2 task of gymnasium-robotics >= 1.4.3; docs/DOOR.md)."""
    reward = 0.1 * jnp.linalg.norm(palm - handle)
    reward = reward - 0.1 * (hinge - OPEN_TARGET) ** 2
    reward = reward - 1e-5 * jnp.sum(qvel ** 2)
    reward = reward + 2.0 * (hinge > 0.2) + 8.0 * (hinge > 1.0) + 10.0 * (hinge > SUCCESS_ANGLE)
    return reward.astype(jnp.float32)


def door_success(hinge: jax.Array) -> jax.Array:
    """Gymnasium's `info["success"]`: the door hinge is at least 1.35 rad open (1.0 / 0.0)."""
    return (hinge >= SUCCESS_ANGLE).astype(jnp.float32)


class AdroitDoor(PipelineEnv):
    """AdroitHandDoor-v1 on MJX (brax `PipelineEnv`; `pipeline_state` is an `mjx.Data`)."""

    def __init__(self, mj_model=None):
        import mujoco
        from brax.io import mjcf

        if mj_model is None:
            mj_model, _ = door_model()
        super().__init__(mjcf.load_model(mj_model), backend="mjx", n_frames=FRAME_SKIP)
        name2id = lambda kind, n: mujoco.mj_name2id(mj_model, kind, n)
        qadr = lambda n: int(mj_model.jnt_qposadr[name2id(mujoco.mjtObj.mjOBJ_JOINT, n)])
        self._hand_idx = np.array([qadr(n) for n in _HAND_JOINTS])
        self._hinge, self._latch = qadr("door_hinge"), qadr("latch")
        self._grasp = name2id(mujoco.mjtObj.mjOBJ_SITE, "S_grasp")
        self._handle = name2id(mujoco.mjtObj.mjOBJ_SITE, "S_handle")
        self._frame = name2id(mujoco.mjtObj.mjOBJ_BODY, "frame")
        lo, hi = mj_model.actuator_ctrlrange.T
        self._act_mid = jnp.asarray((lo + hi) / 2, jnp.float32)
        self._act_half = jnp.asarray((hi - lo) / 2, jnp.float32)
        self._qpos0 = jnp.asarray(mj_model.qpos0, jnp.float32)

    def model_at(self, door_pos: jax.Array):
        """The MJX model with the door frame at `door_pos` (Gymnasium sets `body_pos` at reset)."""
        return self.sys.replace(body_pos=self.sys.body_pos.at[self._frame].set(door_pos))

    def ctrl(self, action: jax.Array) -> jax.Array:
        """Actions in [-1, 1] (clipped) -> joint-position targets spanning each `ctrlrange`."""
        return self._act_mid + jnp.clip(action, -1.0, 1.0) * self._act_half

    def pipeline_init(self, q, qd, act=None, ctrl=None, door_pos=None):
        """Simulator state at (q, qd) with the kinematics the observation needs; the next step
        recomputes everything else. `door_pos` defaults to the model's."""
        from mujoco import mjx

        door_pos = self.sys.body_pos[self._frame] if door_pos is None else door_pos
        data = mjx.make_data(self.sys).replace(qpos=jnp.asarray(q, jnp.float32),
                                                qvel=jnp.asarray(qd, jnp.float32))
        return mjx.kinematics(self.model_at(door_pos), data)

    def task_params(self, state: State) -> jax.Array:
        """What reset draws beyond (qpos, qvel): the door frame's position (a demo's `init_task`)."""
        return state.info["door_pos"]

    def with_task_params(self, state: State, door_pos: jax.Array) -> State:
        """`state` with the door at `door_pos` (simulator kinematics and obs recomputed)."""
        data = self.pipeline_init(state.pipeline_state.qpos, state.pipeline_state.qvel, door_pos=door_pos)
        return state.replace(pipeline_state=data, obs=self.observe(data), info={**state.info, "door_pos": door_pos})

    def reset(self, rng: jax.Array) -> State:
        door_pos = jax.random.uniform(rng, (3,), minval=jnp.asarray(DOOR_LOW), maxval=jnp.asarray(DOOR_HIGH))
        data = self.pipeline_init(self._qpos0, jnp.zeros((self.sys.nv,)), door_pos=door_pos)
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=data, obs=self.observe(data), reward=zero, done=zero,
                     metrics={"success": zero}, info={"door_pos": door_pos})

    def step(self, state: State, action: jax.Array) -> State:
        from mujoco import mjx

        model = self.model_at(state.info["door_pos"])
        data = state.pipeline_state.replace(ctrl=self.ctrl(action))
        data = jax.lax.fori_loop(0, FRAME_SKIP, lambda _, d: mjx.step(model, d), data)
        obs, reward, success = self.outcome(data)
        return state.replace(pipeline_state=data, obs=obs, reward=reward,
                             metrics={**state.metrics, "success": success})

    def observe(self, data) -> jax.Array:
        """The observation of a simulator state (an `mjx.Data` or a `mujoco.MjData`)."""
        return door_obs(data.qpos, self._hand_idx, self._hinge, self._latch,
                        data.site_xpos[self._grasp], data.site_xpos[self._handle])

    def outcome(self, data):
        """(obs, reward, success) after a step. As in Gymnasium after `mj_step`, qpos/qvel are the
        new ones and the site positions those of the last substep's start (mj_step computes the
        kinematics, then integrates)."""
        hinge = data.qpos[self._hinge]
        reward = door_reward(hinge, data.site_xpos[self._grasp], data.site_xpos[self._handle], data.qvel)
        return self.observe(data), reward, door_success(hinge)
