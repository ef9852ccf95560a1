"""The paper's motivating grid world (§3 "Analysis on the Sparse Reward Issue", Fig. 1-2).

`env`: the pure-JAX grid (walls, absorbing goal, BFS expert, exact reachability).
`losses`: the discrete SAC losses. `agent`: the trainer, discrete SAC with the IRL / L2 /
TDIL / TDIL+BC rewards, all methods in one vmapped program. `analysis`: the measurements
against the exact answers. `plots`: the figures. `python -m tdil_jax.gridworld` writes them
(docs/GRIDWORLD.md).
"""

from tdil_jax.gridworld.agent import (METHODS, MULTISTEP_METHODS, AgentConfig, GridTrainer, GridTrainState,
                                      RunResult, make_trainer, select, train_methods)
from tdil_jax.gridworld.analysis import (greedy_steps, multistep_accuracy, reward_contrast, td_ablation,
                                         td_accuracy)
from tdil_jax.gridworld.env import (ACTIONS, GridConfig, GridState, GridWorld, proximity_sets,
                                    reachability, reachability_within, shortest_path, transition_table)

__all__ = ["ACTIONS", "METHODS", "MULTISTEP_METHODS", "AgentConfig", "GridConfig", "GridState",
           "GridTrainState", "GridTrainer", "GridWorld", "RunResult", "greedy_steps", "make_trainer",
           "multistep_accuracy", "proximity_sets", "reachability", "reachability_within",
           "reward_contrast", "select", "shortest_path", "td_ablation", "td_accuracy",
           "train_methods", "transition_table"]
