"""The `Demo` type: selected expert episodes as read-only arrays (format: tdil_jax/demos/__init__.py)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from tdil_jax.demos.schema import EPISODE_KEYS, INIT_KEYS, STEP_KEYS


@dataclasses.dataclass(frozen=True, eq=False)
class Demo:
    """Selected expert episodes, concatenated along the step axis.

    Arrays are read-only numpy arrays with the dtypes of the file format.

    Attributes:
      obs: [T, obs_size] observations.
      action: [T, action_size] actions.
      reward: [T] rewards.
      next_obs: [T, obs_size] observations after each step.
      terminated: [T] true where the episode ended in a terminal state.
      truncated: [T] true where the episode was cut off (time limit).
      episode_start: [E] index of each episode's first step.
      episode_length: [E] number of steps of each episode.
      episode_return: [E] undiscounted return of each episode.
      init_qpos: [E, nq] initial simulator positions.
      init_qvel: [E, nv] initial simulator velocities.
      init_task: [E, m] the task parameters each episode's reset drew (the door's
        position; m = 0 for envs without any), see `tdil_jax.agent.rollout.replay`.
      metadata: the JSON metadata of the file ({} when there is none).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode_start: np.ndarray
    episode_length: np.ndarray
    episode_return: np.ndarray
    init_qpos: np.ndarray
    init_qvel: np.ndarray
    init_task: np.ndarray
    metadata: dict = dataclasses.field(default_factory=dict)

    @property
    def num_episodes(self) -> int:
        """Number of episodes."""
        return int(self.episode_length.shape[0])

    @property
    def num_steps(self) -> int:
        """Total number of steps over all episodes."""
        return int(self.obs.shape[0])

    @property
    def obs_size(self) -> int:
        """Observation dimension."""
        return int(self.obs.shape[1])

    @property
    def action_size(self) -> int:
        """Action dimension."""
        return int(self.action.shape[1])

    def episode(self, i: int) -> dict[str, np.ndarray]:
        """Returns the arrays of one episode.

        Args:
          i: episode index; negative values count from the end.

        Returns:
          Dict with the per-step arrays ``obs, action, reward, next_obs,
          terminated, truncated``, the 1-D ``init_qpos, init_qvel, init_task`` and the
          scalar ``episode_return``; it can be passed back to :func:`save`.

        Raises:
          IndexError: if ``i`` is out of range.
        """
        n = self.num_episodes
        if not -n <= i < n:
            raise IndexError(f"episode {i} out of range; the demo has {n} episode(s)")
        i %= n
        lo = int(self.episode_start[i])
        hi = lo + int(self.episode_length[i])
        ep = {k: getattr(self, k)[lo:hi] for k in STEP_KEYS}
        for k in INIT_KEYS:
            ep[k] = getattr(self, k)[i]
        ep["episode_return"] = self.episode_return[i]
        return ep


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _to_demo(a: Mapping[str, np.ndarray], metadata: dict, num_episodes: int) -> Demo:
    end = int(a["episode_start"][num_episodes - 1] + a["episode_length"][num_episodes - 1])
    fields = {k: _readonly(a[k][:end].copy()) for k in STEP_KEYS}
    fields.update({k: _readonly(a[k][:num_episodes].copy()) for k in EPISODE_KEYS})
    return Demo(**fields, metadata=metadata)


def expert_next_states(demo: Demo) -> np.ndarray:
    """Returns the expert next states s^e_1..s^e_T used by the TDIL reward.

    Args:
      demo: a loaded demo.

    Returns:
      float32 array [num_steps, obs_size] of ``next_obs`` of all selected steps.
    """
    return np.asarray(demo.next_obs, dtype=np.float32)
