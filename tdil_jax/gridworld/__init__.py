"""The paper's motivating grid world (§3 "Analysis on the Sparse Reward Issue", Fig. 1-2).

`layout`: the grid (walls, absorbing goal) and its exact answers (reachability, BFS paths,
proximity sets); `env`: the pure-JAX environment on it. `config`: the agent config and the
methods (IRL / L2 / TDIL / TDIL+BC / multi-step rewards); `networks`, `losses`: discrete SAC
and the multi-step discriminators; `state`: what a run carries; `agent`: `make_trainer`, the
train step; `runner`: all methods x seeds in one vmapped program. `analysis`: the
measurements against the exact answers. `plots`: the figures. `python -m tdil_jax.gridworld`
writes them (docs/GRIDWORLD.md).
"""

from tdil_jax.gridworld.agent import make_trainer
from tdil_jax.gridworld.analysis import (greedy_steps, multistep_accuracy, reward_contrast, td_ablation,
                                         td_accuracy)
from tdil_jax.gridworld.config import METHODS, MULTISTEP_METHODS, AgentConfig
from tdil_jax.gridworld.env import GridState, GridWorld
from tdil_jax.gridworld.layout import (ACTIONS, GridConfig, proximity_sets, reachability, reachability_within,
                                       shortest_path, transition_table)
from tdil_jax.gridworld.networks import multistep_network
from tdil_jax.gridworld.runner import RunResult, select, train_methods
from tdil_jax.gridworld.state import GridTrainer, GridTrainState

__all__ = ["ACTIONS", "METHODS", "MULTISTEP_METHODS", "AgentConfig", "GridConfig", "GridState",
           "GridTrainState", "GridTrainer", "GridWorld", "RunResult", "greedy_steps", "make_trainer",
           "multistep_accuracy", "multistep_network", "proximity_sets", "reachability", "reachability_within",
           "reward_contrast", "select", "shortest_path", "td_ablation", "td_accuracy",
           "train_methods", "transition_table"]
