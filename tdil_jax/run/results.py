"""What a run or a sweep reports at the end: the selected models' returns, the blind-selection
decrease ratio, returns normalised by the demo's, mean ± std over seeds, and the table
printed for a `--seeds/--sweep` program (train, sweep and report all read them from here)."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from tdil_jax.run.metrics import BLIND_KEY, SUCCESS_KEY
from tdil_jax.envs.protocols import metric_names as protocol_names

SELECTED = ("last", "oracle", "blind")   # the selected models of a run, in the order they are reported


def decrease_ratio(blind, oracle):
    """The paper's blind-selection decrease ratio (blind - oracle) / |oracle| (None if undefined)."""
    return None if oracle in (None, 0) or blind is None else (blind - oracle) / abs(oracle)


def normalized(v, demo_return: float):
    """A return over the demo's mean return (None stays None)."""
    return None if v is None else v / demo_return


def summary_returns(selection: dict) -> dict:
    """Last / oracle / blind returns of a run's selection (`selection.json`) and the blind-selection
    decrease ratio; for envs with a success signal also those models' success rates
    (`*_success_rate`); under each perturbed protocol the same models' returns (`robust`)."""
    def of(kind, key):
        return selection.get(kind, {}).get(key)

    out = {"last_return": of("last", "eval/return"), "oracle_return": of("oracle", "eval/return"),
           "blind_return": of("blind", "eval/return"),
           "oracle_env_steps": of("oracle", "env_steps"), "blind_env_steps": of("blind", "env_steps")}
    out["blind_decrease_ratio"] = decrease_ratio(out["blind_return"], out["oracle_return"])
    entries = [v for v in selection.values() if isinstance(v, dict)]
    if any(SUCCESS_KEY in v for v in entries):
        out.update({f"{k}_success_rate": of(k, SUCCESS_KEY) for k in SELECTED})
    names = protocol_names(selection.get("last", {}))
    if names:   # the selected models' returns under each perturbed protocol (selected nominally)
        out["robust"] = {n: {f"{k}_return": of(k, f"eval/{n}/return") for k in SELECTED} for n in names}
        for n in names:
            if any(f"eval/{n}/success_rate" in v for v in entries):
                out["robust"][n].update({f"{k}_success_rate": of(k, f"eval/{n}/success_rate") for k in SELECTED})
    return out


def normalize_summary(summary: dict, demo_return: float) -> dict:
    """`summary_returns` with `*_normalized` beside each selected model's return (robust ones too)."""
    for k in SELECTED:
        summary[f"{k}_normalized"] = normalized(summary[f"{k}_return"], demo_return)
        for r in summary.get("robust", {}).values():   # perturbed protocols (tdil_jax.envs.protocols)
            r[f"{k}_normalized"] = normalized(r[f"{k}_return"], demo_return)
    return summary


def run_returns(rows: list[dict], demo_return: float, blind_key: str = BLIND_KEY) -> dict:
    """Final, oracle-best and blind-best returns of one run's eval rows, and normalised ones."""
    ev = [r for r in rows if "eval/return" in r]
    if not ev:
        return {}
    final = ev[-1]["eval/return"]
    oracle = max(r["eval/return"] for r in ev)
    scored = [r for r in ev if r.get(blind_key) is not None and np.isfinite(r[blind_key])]
    blind_row = max(scored, key=lambda r: r[blind_key]) if scored else None  # first max wins
    blind = None if blind_row is None else blind_row["eval/return"]
    out = {"final_return": final, "oracle_return": oracle, "blind_return": blind,
           "blind_env_steps": None if blind_row is None else blind_row["env_steps"],
           "blind_decrease_ratio": decrease_ratio(blind, oracle)}
    for k in ("final", "oracle", "blind"):
        out[f"{k}_normalized"] = normalized(out[f"{k}_return"], demo_return)
    if SUCCESS_KEY in ev[-1]:  # envs with a success signal (door)
        out["final_success_rate"] = ev[-1][SUCCESS_KEY]
    oracle_row = max(ev, key=lambda r: r["eval/return"])   # first max wins, as above
    rows_of = {"final": ev[-1], "oracle": oracle_row, "blind": blind_row}
    robust = {}
    for name in protocol_names(ev[-1]):   # the nominally selected models, perturbed
        robust[name] = {f"{k}_normalized": None if r is None or f"eval/{name}/return" not in r
                        else r[f"eval/{name}/return"] / demo_return for k, r in rows_of.items()}
    if robust:
        out["robust"] = robust
    return out


def mean_std(xs) -> dict:
    """Mean and std of the values that are not None, and how many there were."""
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(np.mean(xs)), "std": float(np.std(xs)), "n": len(xs)}


def summarize(rows: list[dict], runs: list[dict], demo_return: float, field: Optional[str]) -> list[dict]:
    """One entry per sweep value: mean +- std over its seeds of the normalised returns."""
    by_run: dict[int, list] = {}
    for r in rows:
        by_run.setdefault(r["seed"], []).append(r)
    groups: dict[Any, list] = {}
    for run in runs:
        res = run_returns(sorted(by_run.get(run["run"], []), key=lambda r: r["env_steps"]), demo_return)
        run.update(res)
        groups.setdefault(run["value"], []).append(run)
    table = []
    for value, rs in groups.items():
        entry = {"field": field, "value": value, "runs": [r["run"] for r in rs]}
        for k in ("final", "oracle", "blind"):
            entry[f"{k}_normalized"] = mean_std([r.get(f"{k}_normalized") for r in rs])
        if any("final_success_rate" in r for r in rs):
            entry["final_success_rate"] = mean_std([r.get("final_success_rate") for r in rs])
        names = [n for n in rs[0].get("robust", {})]
        if names:
            entry["robust"] = {n: {f"{k}_normalized": mean_std([r.get("robust", {}).get(n, {}).get(f"{k}_normalized")
                                                                for r in rs]) for k in ("final", "oracle", "blind")}
                               for n in names}
        table.append(entry)
    return table


def format_value(v, sep: str = "/") -> str:
    """A sweep value as text: 0.1 -> '0.1', (1, 0.5) -> '1/0.5' (`sep` between components)."""
    if isinstance(v, (tuple, list)):
        return sep.join(f"{x:g}" for x in v)
    return f"{v:g}"


def format_mean_std(ms: dict, empty: str = "-") -> str:
    """A `mean_std` as 'mean ± std' (three decimals), `empty` when it holds no value."""
    return empty if ms["mean"] is None else f"{ms['mean']:.3f} ± {ms['std']:.3f}"


def format_table(table: list[dict], field: Optional[str]) -> str:
    """`summarize`'s entries as text: one line per sweep value, mean ± std of each selected model."""
    f = format_mean_std

    names = list(table[0].get("robust", {})) if table else []   # perturbed protocols: final model
    head = (f"{field or 'runs':>12}  {'seeds':>5}  {'final':>15}  {'oracle':>15}  {'blind':>15}"
            + "".join(f"  {n:>18}" for n in names))
    lines = [head, "-" * len(head)]
    for e in table:
        v = "-" if e["value"] is None else format_value(e["value"])
        lines.append(f"{v:>12}  {len(e['runs']):>5}  {f(e['final_normalized']):>15}  "
                     f"{f(e['oracle_normalized']):>15}  {f(e['blind_normalized']):>15}"
                     + "".join(f"  {f(e['robust'][n]['final_normalized']):>18}" for n in names))
    return "\n".join(lines)
