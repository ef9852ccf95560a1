"""The grid world's training, saved once as a reference for restructures that must not change
behaviour (issue 18): the SHA-256 of every leaf of the final train state and of every metric
curve of `train_methods`, for the run that tests/test_gridworld.py's `trained` fixture
trains (L2, TDIL and multi-step TDIL, one seed, 1,200 iterations), so the check costs no
compile of its own. Digests rather than arrays: the run's state is ~2 MB.

    PYTHONPATH=$PWD python tests/reference_gridworld.py   # rewrites tests/data/gridworld_ref.json

The configs are pinned by their full field dicts in the JSON. Only public entry points are
called (make_trainer, train_methods).

Digests hold only on the platform the reference was made on (recorded in the JSON,
tests/platform_ref.py). Elsewhere `check` compares the metric curves, saved in full in
gridworld_ref_curves.npz, on two scales:
  * the short stream: the first PREFIX iterations of every float curve within
    PREFIX_RTOL x the curve's scale. Sampling discrete actions turns a rounding difference
    into another trajectory only once a probability crosses a sampled uniform, which takes
    many updates; before that the curves agree to float rounding;
  * the long stream: each method's greedy steps to the goal at the end within STEPS_TOL.
Measured (`--spread`, 2026-12-17): the same three methods in a vmapped batch of 4 (the same
math summed in another order) stay within 1.5e-4 of PREFIX_RTOL's bound over the prefix; two
different seeds, i.e. a fully chaotic divergence, end with the same greedy steps (gap 0) while
their other curves' last-200-iteration means differ by up to 2.3 x 25 % of the curve's scale
(2.6 x before the update order of issue 31),
so only the outcome is compared at the end. A change of the math moves the first iterations
by far more than PREFIX_RTOL: `python tests/reference_gridworld.py --check --mutation
reward_sign` (the critic regresses on -r) fails with e.g. "critic_loss [l2], first 50
iterations: max |diff| 0.12 > bound 0.000155", and `--mutation no_entropy` likewise.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

REF_JSON = Path(__file__).parent / "data" / "gridworld_ref.json"
CURVES_NPZ = REF_JSON.with_name("gridworld_ref_curves.npz")

# the portable comparison (module docstring); bounds from the spread measured between
# platforms of the development machine (`--spread`: XLA options that change the arithmetic)
PREFIX, PREFIX_RTOL, ATOL = 50, 1e-3, 1e-6
FINAL, FINAL_RTOL, STEPS_TOL = 200, 0.25, 4   # FINAL / FINAL_RTOL: only `--spread` reports them

# the `trained` fixture of tests/test_gridworld.py, on the default GridConfig()
AGENT = dict(methods=("l2", "tdil", "tdil_ms"), seeds=1, multistep_ks=(1, 2))


def as_dict(cfg) -> dict:
    """A frozen config's fields as JSON values (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def digests(result) -> dict[str, str]:
    """key -> SHA-256 of the bytes, dtype and shape of each final-state leaf (PRNG keys as
    their data) and each metric curve of a `RunResult`."""
    def sha(x):
        x = np.ascontiguousarray(x)
        return hashlib.sha256(f"{x.dtype}{x.shape}".encode() + x.tobytes()).hexdigest()

    out = {}
    for path, x in jax.tree_util.tree_flatten_with_path(result.state)[0]:
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        out[f"state{jax.tree_util.keystr(path)}"] = sha(jax.device_get(x))
    out.update({f"metrics/{k}": sha(v) for k, v in result.metrics.items()})
    return out


def curves(result) -> dict[str, np.ndarray]:
    """The metric curves of a `RunResult` ([methods, seeds, iterations])."""
    return {k: np.asarray(v) for k, v in result.metrics.items()}


def check(result, exact: bool | None = None) -> list[str]:
    """`result` against the saved reference: every digest when on the reference's platform (or
    `exact`), else the portable comparison of the module docstring. Returns the problems."""
    import platform_ref

    saved = json.loads(REF_JSON.read_text())
    if exact is None:
        exact = platform_ref.same_platform(saved.get("platform"))
    if exact:
        got = digests(result)
        if sorted(got) != sorted(saved["sha256"]):
            return [f"leaves differ: {sorted(set(got) ^ set(saved['sha256']))[:5]}"]
        return [f"{k}: digest differs" for k, v in saved["sha256"].items() if got[k] != v]
    got, bad = curves(result), []
    with np.load(CURVES_NPZ) as f:
        want = dict(f)
    if sorted(got) != sorted(want):
        return [f"curves differ: {sorted(set(got) ^ set(want))}"]
    methods = saved["agent"]["methods"]
    for k in sorted(want):
        w, g = want[k].astype(np.float64), got[k].astype(np.float64)
        if w.shape != g.shape:
            bad.append(f"{k}: shape {g.shape} where the reference has {w.shape}")
            continue
        if k == "steps_to_goal":
            for m, x, y in zip(methods, g[:, :, -1].ravel(), w[:, :, -1].ravel()):
                if abs(x - y) > STEPS_TOL:
                    bad.append(f"{k} [{m}] at the end: {x:.0f} vs the reference's {y:.0f} (tolerance {STEPS_TOL})")
            continue
        for i, m in enumerate(methods):
            a, b = g[i, ..., :PREFIX], w[i, ..., :PREFIX]
            bound = ATOL + PREFIX_RTOL * float(np.max(np.abs(b)))
            err = float(np.max(np.abs(a - b)))
            if err > bound:
                bad.append(f"{k} [{m}], first {PREFIX} iterations: max |diff| {err:.3g} > bound {bound:.3g}")
    return bad


def _train():
    from tdil_jax.gridworld import AgentConfig, GridConfig, make_trainer, train_methods

    grid, agent = GridConfig(), AgentConfig(**AGENT)
    return grid, agent, train_methods(make_trainer(grid, agent))


def spread() -> dict:
    """The portable comparison's margins against the same three methods trained in a vmapped
    batch with a fourth (tdil+bc after them: a batch of 4 instead of 3, the same keys, so the
    same math summed in another order, as on another CPU): per check, the largest
    |diff| / bound seen (1 is the bound), and how many curves differ in their bits."""
    from tdil_jax.gridworld import AgentConfig, GridConfig, make_trainer, train_methods

    res = train_methods(make_trainer(GridConfig(), AgentConfig(**{**AGENT, "methods": (*AGENT["methods"], "tdil_bc")})))
    one = {k: v[:3] for k, v in curves(res).items()}
    with np.load(CURVES_NPZ) as f:
        want = dict(f)
    saved = json.loads(REF_JSON.read_text())
    worst = {"prefix": 0.0, "final": 0.0, "steps": 0.0}
    for k, w in want.items():
        w, g = w.astype(np.float64), one[k].astype(np.float64)
        if k == "steps_to_goal":
            worst["steps"] = max(worst["steps"], float(np.max(np.abs(g[..., -1] - w[..., -1]))) / STEPS_TOL)
            continue
        for i in range(w.shape[0]):
            b = w[i, ..., :PREFIX]
            worst["prefix"] = max(worst["prefix"], float(np.max(np.abs(g[i, ..., :PREFIX] - b)))
                                  / (ATOL + PREFIX_RTOL * float(np.max(np.abs(b)))))
            b = w[i, ..., -FINAL:]
            worst["final"] = max(worst["final"], abs(float(np.mean(g[i, ..., -FINAL:])) - float(np.mean(b)))
                                 / (ATOL + FINAL_RTOL * float(np.max(np.abs(b)))))
    # the long stream's bound against full chaos: two seeds are two unrelated trajectories, so
    # the gap between their final means bounds what a chaotic divergence can do there
    two = curves(train_methods(make_trainer(GridConfig(), AgentConfig(**{**AGENT, "seeds": 2}))))
    seeds_gap = 0.0
    for k, v in two.items():
        if k == "steps_to_goal":
            continue
        for i in range(v.shape[0]):
            a, b = v[i, 0, -FINAL:].astype(np.float64), v[i, 1, -FINAL:].astype(np.float64)
            seeds_gap = max(seeds_gap, abs(a.mean() - b.mean()) / (ATOL + FINAL_RTOL * max(np.abs(a).max(), np.abs(b).max())))
    steps_gap = float(np.max(np.abs(two["steps_to_goal"][:, 0, -1] - two["steps_to_goal"][:, 1, -1])))
    return {"worst_fraction_of_bound": worst, "curves_differing_in_bits":
            int(sum(not np.array_equal(one[k], want[k]) for k in want)), "of": len(want),
            "methods": saved["agent"]["methods"],
            "seed0_vs_seed1_final_fraction_of_bound": seeds_gap, "seed0_vs_seed1_final_steps_gap": steps_gap}


def _mutate(name: str):
    """Monkeypatches one deliberate change of the math (for `--mutation`)."""
    from tdil_jax.gridworld import agent

    make = agent.make_losses
    if name == "reward_sign":   # the critic regresses on -r: the reward's sign flipped
        def mutated(*a, **k):
            ls = make(*a, **k)
            return ls._replace(critic_loss=lambda *x: ls.critic_loss(*x[:6], -x[6], *x[7:]))
    elif name == "no_entropy":  # the actor loss without its entropy term (alpha -> 0 there)
        def mutated(*a, **k):
            ls = make(*a, **k)
            return ls._replace(actor_loss=lambda p, q, alpha, *x: ls.actor_loss(p, q, 0.0 * alpha, *x))
    else:
        raise SystemExit(f"unknown mutation {name!r}; known: reward_sign, no_entropy")
    agent.make_losses = mutated


def main(argv=None) -> int:
    import platform_ref

    p = platform_ref.reference_parser(__doc__, ("reward_sign", "no_entropy"),
                                      "the portable margins against another reduction order of the "
                                      "same math (a batch of 4 methods) and another seed, as JSON")
    args = p.parse_args(argv)
    if args.spread:
        print(json.dumps(spread(), indent=1))
        return 0
    if args.check or args.mutation:
        if args.mutation:
            _mutate(args.mutation)
        bad = check(_train()[2])
        print(f"{len(bad)} problems" + "".join(f"\n  {m}" for m in bad[:12]), file=sys.stderr)
        return 1 if bad else 0
    grid, agent, result = _train()
    d = digests(result)
    REF_JSON.parent.mkdir(exist_ok=True)
    np.savez_compressed(CURVES_NPZ, **curves(result))
    REF_JSON.write_text(json.dumps({"grid": as_dict(grid), "agent": as_dict(agent), "sha256": d,
                                    "platform": platform_ref.fingerprint()}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {REF_JSON} ({len(d)} digests) and {CURVES_NPZ}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    sys.exit(main())
