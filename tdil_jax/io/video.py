"""Rendering rollouts with MuJoCo's offscreen renderer and writing MP4 files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tdil_jax.io import atomic_path


def _mj_model(env):
    sys = getattr(env, "sys", None)
    model = getattr(sys, "mj_model", None)
    if model is None:
        raise ValueError(f"{type(env).__name__} has no MuJoCo model to render; videos need an MJX env")
    return model


def render_frames(env, qpos, qvel, height: int = 240, width: int = 320, camera=None) -> np.ndarray:
    """RGB frames [T, H, W, 3] of simulator states. Set MUJOCO_GL=egl (GPU or Mesa) or osmesa."""
    import mujoco

    model = _mj_model(env)
    if camera is None:
        names = [model.camera(i).name for i in range(model.ncam)]
        camera = "track" if "track" in names else -1
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        for q, qd in zip(np.asarray(qpos), np.asarray(qvel)):
            data.qpos[:], data.qvel[:] = q, qd
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    return np.stack(frames)


def write_mp4(path: str | Path, frames: np.ndarray, fps: float) -> Path:
    """Writes frames to an MP4 atomically (temp file + rename)."""
    import imageio.v2 as imageio

    with atomic_path(path, suffix=".mp4") as tmp:
        imageio.mimwrite(tmp, list(frames), fps=fps, macro_block_size=1)
    return Path(path)


def video_stride(env_dt: float, max_fps: float = 60.0) -> tuple[int, float]:
    """(frame stride, fps) so the video plays in real time at no more than max_fps."""
    fps = 1.0 / float(env_dt)
    stride = max(1, math.ceil(fps / max_fps))
    return stride, fps / stride
