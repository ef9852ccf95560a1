"""The evaluation row: what one evaluation of one run reports, the same for single runs
(loop.run), sweeps (sweep.run_sweep) and `python -m tdil_jax.evaluate`."""

from __future__ import annotations

from typing import Mapping, Optional

import numpy as np

BLIND_KEY = "eval/relative_reward"  # what blind model selection maximises (SPEC §8)
SUCCESS_KEY = "eval/success_rate"   # envs with a success signal (door): fraction of episodes that succeeded


def eval_row(ev: Mapping, demo_return: Optional[float] = None) -> dict:
    """Metrics of one run's evaluation episodes.

    Args:
      ev: the evaluator's host outputs: `return` and `length` [episodes]; learners with a
        transition discriminator add `score` [episodes] (sum_j D(s', s^e_j) along each
        episode) and `expert_score` (the same sum over the demo's own next states); envs
        with a success signal add `success` [episodes] (1 where an episode succeeded).
      demo_return: the demo's mean episode return; given, the row has the normalised return.

    Returns:
      `eval/return`, `eval/return_std`, `eval/length`; with `success`, `eval/success_rate`;
      with a score, `eval/tdil_return`,
      `eval/expert_score` and the relative reward `eval/relative_reward` = agent / expert
      score (paper, appendix "Blind model selection"; NaN when the expert scores 0); with
      `demo_return`, `eval/normalized_return` = mean return / demo return.
    """
    ret = float(np.mean(ev["return"]))
    row = {"eval/return": ret, "eval/return_std": float(np.std(ev["return"])),
           "eval/length": float(np.mean(ev["length"]))}
    if "success" in ev:
        row[SUCCESS_KEY] = float(np.mean(np.asarray(ev["success"]) > 0))
    if "expert_score" in ev:
        agent, expert = float(np.mean(ev["score"])), float(ev["expert_score"])
        row.update({"eval/tdil_return": agent, "eval/expert_score": expert,
                    BLIND_KEY: agent / expert if expert > 0 else float("nan")})
    if demo_return is not None:
        row["eval/normalized_return"] = ret / demo_return
    return row
