"""The evaluation row: what one evaluation of one run reports, the same for single runs
(loop.run), sweeps (sweep.run_sweep) and `python -m tdil_jax.evaluate`."""

from __future__ import annotations

from typing import Mapping, Optional

import numpy as np

BLIND_KEY = "eval/relative_reward"  # what blind model selection maximises (docs/DESIGN.md §8)
SUCCESS_KEY = "eval/success_rate"   # envs with a success signal (door): fraction of episodes that succeeded


def eval_row(ev: Mapping, demo_return: Optional[float] = None) -> dict:
    """Metrics of one run's evaluation episodes.

    Args:
      ev: the evaluator's host outputs: `return` and `length` [episodes]; learners with a
        transition discriminator add `score` [episodes] (sum_j D(s', s^e_j) along each
        episode) and `expert_score` (the same sum over the demo's own next states); envs
        with a success signal add `success` [episodes] (1 where an episode succeeded);
        locomotion envs add `forward` [episodes] (the torso's x at the last step).
      demo_return: the demo's mean episode return; given, the row has the normalised return.

    Returns:
      `eval/return`, `eval/return_std`, `eval/length`; with `success`, `eval/success_rate`;
      with `forward`, `eval/forward` (mean distance covered: a long episode that covers
      little is standing still);
      with a score, `eval/tdil_return`,
      `eval/expert_score` and the relative reward `eval/relative_reward` = agent / expert
      score (paper, appendix "Blind model selection"; NaN when the expert scores 0); with
      `demo_return`, `eval/normalized_return` = mean return / demo return. Each perturbed
      protocol of the outputs (`<name>/return`, ... ) adds the same under `eval/<name>/`.
    """
    ret = float(np.mean(ev["return"]))
    row = {"eval/return": ret, "eval/return_std": float(np.std(ev["return"])),
           "eval/length": float(np.mean(ev["length"]))}
    if "success" in ev:
        row[SUCCESS_KEY] = float(np.mean(np.asarray(ev["success"]) > 0))
    if "forward" in ev:
        row["eval/forward"] = float(np.mean(ev["forward"]))
    if "expert_score" in ev:
        agent, expert = float(np.mean(ev["score"])), float(ev["expert_score"])
        row.update({"eval/tdil_return": agent, "eval/expert_score": expert,
                    BLIND_KEY: agent / expert if expert > 0 else float("nan")})
    if demo_return is not None:
        row["eval/normalized_return"] = ret / demo_return
    for name in protocol_names(ev):   # perturbed evaluations (tdil_jax.envs.protocols)
        r = float(np.mean(ev[f"{name}/return"]))
        row.update({f"eval/{name}/return": r, f"eval/{name}/return_std": float(np.std(ev[f"{name}/return"])),
                    f"eval/{name}/length": float(np.mean(ev[f"{name}/length"]))})
        if f"{name}/forward" in ev:
            row[f"eval/{name}/forward"] = float(np.mean(ev[f"{name}/forward"]))
        if f"{name}/success" in ev:
            row[f"eval/{name}/success_rate"] = float(np.mean(np.asarray(ev[f"{name}/success"]) > 0))
        if demo_return is not None:
            row[f"eval/{name}/normalized_return"] = r / demo_return
    return row


def protocol_names(ev: Mapping) -> list[str]:
    """The perturbed-evaluation protocols in an evaluator's outputs (`<name>/return` keys)."""
    return [k[: -len("/return")] for k in ev if k.endswith("/return") and "/" not in k[: -len("/return")]]


def robust_panel(protocol_specs) -> tuple[str, ...]:
    """The learning-curve panel of the normalised return, nominal and under each perturbed
    protocol of a config's `eval_protocols` (empty when there are none)."""
    from tdil_jax.envs.protocols import parse_all

    names = [p.name for p in parse_all(protocol_specs)]
    return ("eval/normalized_return", *(f"eval/{n}/normalized_return" for n in names)) if names else ()


def plot_keys(cfg) -> tuple:
    """The learning curve's panels for `cfg`: the normalised return (beside it, under each
    perturbed evaluation protocol), the distance covered (`eval/forward`, locomotion envs: the
    standing-still check), then the algorithm's own (`Algorithm.plot_keys`)."""
    from tdil_jax.config import algorithms

    robust = robust_panel(cfg.eval_protocols)
    return ("eval/normalized_return", *([robust] if robust else []), "eval/forward",
            *algorithms.get(cfg.algo).plot_keys)
