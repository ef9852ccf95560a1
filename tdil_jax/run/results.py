"""The end-of-run report, computed one way for one run and for R runs (train, sweep, expert,
report and evaluate read it from here): each run's selected models (`update_selection`, the
same bookkeeping the loop keeps in selection.json) and their returns, the blind-selection
decrease ratio, returns normalised by the demo's, mean ± std over seeds per sweep value, and
the table printed at the end."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from tdil_jax.envs.protocols import metric_names as protocol_names
from tdil_jax.run.metrics import BLIND_KEY, SUCCESS_KEY

KINDS = ("oracle", "blind", "last")      # the selected models, as selection.json and best_*/ name them
SELECTED = ("final", "oracle", "blind")  # the same in the report's order and names (final = last)
REPORT_VERSION = 1


def update_selection(selection: dict, row: dict) -> list[str]:
    """Records this evaluation in `selection`; returns the kinds (`KINDS`) whose model it now is:
    best ground-truth return (oracle), best relative reward (blind), and always the last."""
    kinds = []
    for kind, key in (("oracle", "eval/return"), ("blind", BLIND_KEY)):
        v = row.get(key)
        if v is None or not np.isfinite(v):
            continue
        if kind not in selection or v > selection[kind]["value"]:   # the first maximum wins
            selection[kind] = {"value": v, "env_steps": row["env_steps"], **_scores(row)}
            kinds.append(kind)
    selection["last"] = {"env_steps": row["env_steps"], **_scores(row)}
    return [*kinds, "last"]


def _scores(row: dict) -> dict:
    """What a selected model is remembered by: its return, its success rate where there is one,
    and the same under each perturbed evaluation protocol."""
    keys = ("eval/return", SUCCESS_KEY, *(f"eval/{n}/{m}" for n in protocol_names(row) for m in ("return", "success_rate")))
    return {k: row[k] for k in keys if k in row}


def selection_of(rows: list[dict]) -> dict:
    """The selection a run's evaluation rows (in order) give, as the loop builds it."""
    selection: dict = {}
    for r in rows:
        if "eval/return" in r:
            update_selection(selection, r)
    return selection


def decrease_ratio(blind, oracle):
    """The paper's blind-selection decrease ratio (blind - oracle) / |oracle| (None if undefined)."""
    return None if oracle in (None, 0) or blind is None else (blind - oracle) / abs(oracle)


def normalized(v, demo_return: Optional[float]):
    """A return over the demo's mean return (None without a return or a demo)."""
    return None if v is None or demo_return is None else v / demo_return


def run_entry(selection: dict, demo_return: Optional[float]) -> dict:
    """One run's line of the report, from its selection: the final (last), oracle- and
    blind-selected models' returns, steps, normalised returns and success rates, the decrease
    ratio, and under each perturbed protocol the same models' normalised returns (`robust`)."""
    of = {k: selection.get(kind, {}) for k, kind in zip(SELECTED, ("last", "oracle", "blind"))}
    out: dict[str, Any] = {}
    for k, s in of.items():
        out[f"{k}_return"] = s.get("eval/return")
        out[f"{k}_env_steps"] = s.get("env_steps")
        out[f"{k}_normalized"] = normalized(s.get("eval/return"), demo_return)
    out["blind_decrease_ratio"] = decrease_ratio(out["blind_return"], out["oracle_return"])
    if any(SUCCESS_KEY in s for s in of.values()):   # envs with a success signal (door)
        out.update({f"{k}_success_rate": s.get(SUCCESS_KEY) for k, s in of.items()})
    robust = {}
    for name in protocol_names(of["final"]):   # the nominally selected models, perturbed
        robust[name] = {f"{k}_normalized": normalized(s.get(f"eval/{name}/return"), demo_return)
                        for k, s in of.items()}
        robust[name].update({f"{k}_return": s.get(f"eval/{name}/return") for k, s in of.items()})
        if any(f"eval/{name}/success_rate" in s for s in of.values()):
            robust[name].update({f"{k}_success_rate": s.get(f"eval/{name}/success_rate") for k, s in of.items()})
    if robust:
        out["robust"] = robust
    return out


def entries_from_rows(rows: list[dict], runs: list[dict], demo_return: Optional[float]) -> list[dict]:
    """Each run's report entry from metrics rows (`seed` = the run's id), selected as the loop selects."""
    return [{**run, **run_entry(selection_of(sorted((r for r in rows if r.get("seed") == run["run"]),
                                                     key=lambda r: r["env_steps"])), demo_return)} for run in runs]


def report(info: dict, runs: list[dict], selections: list[dict], field: Optional[str]) -> dict:
    """The end-of-run report (report.json): `info` (env, algo, demo_return, env_steps, wall
    clock, device, preset, config, ...), each run's entry (`runs[i]`: its id, seed and swept
    value, updated with `run_entry` of `selections[i]`) and the table over seeds per value."""
    demo_return = info.get("demo_return")
    entries = [{**run, **run_entry(sel, demo_return)} for run, sel in zip(runs, selections)]
    table = summarize(entries, field)
    return {"report_version": REPORT_VERSION, **info, "sweep_field": field, "num_runs": len(entries),
            "normalized_by": "demo return", "blind_key": BLIND_KEY, "runs": entries, "table": table,
            "table_text": format_table(table, field)}


def mean_std(xs) -> dict:
    """Mean and std of the values that are not None, and how many there were."""
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(np.mean(xs)), "std": float(np.std(xs)), "n": len(xs)}


def summarize(entries: list[dict], field: Optional[str]) -> list[dict]:
    """One line per sweep value: mean +- std over its seeds of the runs' normalised returns."""
    groups: dict[Any, list] = {}
    for run in entries:
        groups.setdefault(_hashable(run.get("value")), []).append(run)
    table = []
    for rs in groups.values():
        entry = {"field": field, "value": rs[0].get("value"), "runs": [r.get("run") for r in rs]}
        for k in SELECTED:
            entry[f"{k}_normalized"] = mean_std([r.get(f"{k}_normalized") for r in rs])
        if any("final_success_rate" in r for r in rs):
            entry["final_success_rate"] = mean_std([r.get("final_success_rate") for r in rs])
        names = list(rs[0].get("robust", {}))
        if names:
            entry["robust"] = {n: {f"{k}_normalized": mean_std([r.get("robust", {}).get(n, {}).get(f"{k}_normalized")
                                                                for r in rs]) for k in SELECTED}
                               for n in names}
        table.append(entry)
    return table


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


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
