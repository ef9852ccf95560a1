"""Single-run streams at tiny sizes, saved once as a reference for restructures that must not
change behaviour (issue 18): TDIL (tdil+bc) and the plain SAC expert trainer on `point`,
two chunks each through the host loop. A stream is the final train state's every leaf and
every evaluation row (train metrics and the eval row: return, normalised return, relative
reward), wall-clock times left out.

    PYTHONPATH=$PWD python tests/reference_streams.py     # rewrites tests/data/streams_ref.*

Inputs are pinned here: the demo is tests/data/streams_demo.npz and each config is rebuilt
from its full field dict in streams_ref.json, so preset changes do not move the reference.
Only public, stable entry points are called (train.run_tdil, loop.run, make_sac_trainer).

The JSON records the platform it was made on (tests/platform_ref.py). There the streams must
match bit for bit; on any other platform `compare` allows each float array a difference of
PORTABLE_RTOL x its largest magnitude (+ PORTABLE_ATOL), integers, booleans and keys exactly.
Why that bound (measured with `python tests/reference_streams.py --spread`, numbers beside
`SPREAD` below): these streams are short (80 updates of 16-unit networks), so rounding has
little room to be amplified into chaos; the same math summed in another order (a vmapped
run) moves the arrays by at most 1.8e-5 of their scale, and PORTABLE_RTOL = 1e-3 leaves a
factor 54 above it. A real change of the math moves what it touches by 1e-2 and more:
`python tests/reference_streams.py --check --mutation NAME` runs the streams with one such
change, a sign flipped in the BC loss (`bc_sign`) or the expert critic step dropped
(`no_expert_critic`), and the portable comparison fails on each, by factors of 25 and more.
(On the development CPU no XLA option tried moves a bit of these programs: --xla_cpu_max_isa
AVX2 / SSE4_2, XNNPACK off, vector width 128, fast math, O0, platform-dependent math off,
multi-threaded Eigen; so tests/test_portable_refs.py forces the portable path instead.)
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

DATA = Path(__file__).parent / "data"
DEMO = DATA / "streams_demo.npz"
REF_NPZ = DATA / "streams_ref.npz"
REF_JSON = DATA / "streams_ref.json"

# The tiny sizes of both streams (two 40-step chunks, evaluated after each).
TINY = dict(num_envs=4, updates_per_env_step=1.0, chunk_env_steps=40, eval_every=40, warmup_steps=32,
            total_env_steps=112, batch_size=16, buffer_size=512, hidden_sizes=(16, 16),
            disc_hidden_sizes=(16, 16), eval_episodes=2, episode_length=20, checkpoint_every=40,
            keep_checkpoints=1)
# name -> config overrides; "sac" is the plain SAC expert trainer on the env's reward
STREAMS = {"tdil+bc": dict(TINY, algo="tdil", variant="tdil+bc"), "sac": dict(TINY)}


def make_demo(path: Path) -> None:
    """Two episodes of a scripted expert on point (move straight to the goal)."""
    import jax.numpy as jnp

    from tdil_jax import demos
    from tdil_jax.envs import make_env
    from tdil_jax.agent.rollout import collect_episodes

    env = make_env("point")
    policy = lambda params, obs: jnp.clip((jnp.asarray([1.0, 1.0]) - obs) * 5.0, -1.0, 1.0)
    eps = collect_episodes(env, policy, None, [jax.random.PRNGKey(i) for i in range(2)], 20)
    demos.save(path, eps, {"env": "point"})


def configs(saved: dict | None = None) -> dict:
    """name -> Config: from the pinned field dicts of the reference when given, else from STREAMS."""
    from tdil_jax.config import make_config

    if saved is not None:
        return {k: make_config(v["env"], {f: x for f, x in v.items() if f != "env"}) for k, v in saved.items()}
    return {k: make_config("point", v) for k, v in STREAMS.items()}


def flat(prefix: str, tree) -> dict:
    """Leaves of `tree` keyed by their path."""
    leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]
    return {prefix + jax.tree_util.keystr(p): np.asarray(x) for p, x in leaves}


# JSON files of a run directory whose bytes are deterministic (no wall-clock times)
RUN_FILES = ("config.json", "selection.json")

# The portable bound: |got - want| <= PORTABLE_ATOL + PORTABLE_RTOL * max|want| per array.
PORTABLE_RTOL, PORTABLE_ATOL = 1e-3, 1e-6
# The bound's basis (`--spread`, on the development CPU, 2026-12-17): the TDIL stream trained as
# run 0 of a 2-seed program (batched matmuls: the same math summed in another order) differs
# from the single-run reference in 86 of its arrays by at most 1.8e-5 of an array's scale;
# integers, counters and keys stay equal. 1e-3 leaves a factor 54 for another CPU's
# reordering. The deliberate changes of `--mutation` exceed it: bc_sign moves the first
# evaluation's return by 1.02 (bound 0.041) and the actor's parameters by far more.
SPREAD = {"vmapped_run0_vs_single": 1.8e-5}


def compare(saved: dict, got: dict, exact: bool) -> list[str]:
    """The arrays of `got` that differ from `saved` (name -> array): bit for bit when `exact`,
    else beyond the portable bound (non-float arrays always exactly). One line per array."""
    bad = []
    for k in sorted(set(saved) | set(got)):
        if k not in saved or k not in got:
            bad.append(f"{k}: only in {'the run' if k in got else 'the reference'}")
            continue
        w, g = np.asarray(saved[k]), np.asarray(got[k])
        if w.dtype != g.dtype or w.shape != g.shape:
            bad.append(f"{k}: {g.dtype}{g.shape} where the reference has {w.dtype}{w.shape}")
        elif exact or not np.issubdtype(w.dtype, np.floating):
            if not np.array_equal(w, g, equal_nan=True):
                bad.append(f"{k}: differs{'' if exact else ' (not a float: must match exactly)'}")
        else:
            scale = float(np.max(np.abs(w))) if w.size else 0.0
            err = float(np.max(np.abs(g.astype(np.float64) - w))) if w.size else 0.0
            same_nan = np.array_equal(np.isnan(w), np.isnan(g))
            if not same_nan or err > PORTABLE_ATOL + PORTABLE_RTOL * scale:
                bad.append(f"{k}: max |diff| {err:.3g} > bound {PORTABLE_ATOL + PORTABLE_RTOL * scale:.3g} "
                           f"(rtol {PORTABLE_RTOL:g} x scale {scale:.3g})")
    return bad


def close_json(a, b, path: str = "") -> list[str]:
    """Where two JSON values differ beyond the portable bound (numbers) or at all (the rest)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{path}: keys {sorted(set(a) ^ set(b))} differ"]
        return [m for k in a for m in close_json(a[k], b[k], f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: lengths {len(a)} != {len(b)}"]
        return [m for i, (x, y) in enumerate(zip(a, b)) for m in close_json(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        ok = abs(a - b) <= PORTABLE_ATOL + PORTABLE_RTOL * abs(b)
        return [] if ok else [f"{path}: {a!r} vs the reference's {b!r}"]
    return [] if a == b else [f"{path}: {a!r} vs the reference's {b!r}"]


def run_streams(cfgs: dict, out_root: Path) -> tuple[dict, dict]:
    """(name -> {key: array}, name -> {file: text}): the final state's leaves and the eval rows
    of each stream, and the deterministic JSON files of its run directory."""
    from tdil_jax import demos, train
    from tdil_jax.run import loop
    from tdil_jax.envs import make_env
    from tdil_jax.agent.trainer import make_sac_trainer

    out, files = {}, {}
    for name, cfg in cfgs.items():
        if name != "sac":
            demo = demos.load(DEMO, cfg.num_demos, obs_size=2, action_size=2)
            res, _ = train.run_tdil(cfg, out_root / name, quiet=True, env_and_demo=(make_env(cfg.env), demo))
        else:
            res = loop.run(make_sac_trainer(cfg), out_root / name, quiet=True)
        arrays = flat("state", res.state)
        for i, row in enumerate(res.history):
            arrays.update({f"row{i}/{k}": np.asarray(v) for k, v in row.items() if k != "time_s"})
        out[name] = arrays
        files[name] = {f: _deterministic((out_root / name / f).read_text()) for f in RUN_FILES}
    return out, files


def _deterministic(text: str) -> str:
    """A run file's JSON less what describes the machine, not the run (installed versions)."""
    d = json.loads(text)
    d.pop("versions", None) if isinstance(d, dict) else None
    return json.dumps(d, indent=1)


def check(tmp: Path, exact: bool | None = None) -> list[str]:
    """Runs the streams from the saved reference's configs and compares them with it: bit for
    bit on the reference's platform (or when `exact`), within the portable bound elsewhere.
    Returns the problems, one line each (empty: the streams match)."""
    import platform_ref

    info = json.loads(REF_JSON.read_text())
    if exact is None:
        exact = platform_ref.same_platform(info.get("platform"))
    return compare_run(run_streams(configs(info["configs"]), tmp), exact)


def compare_run(run: tuple[dict, dict], exact: bool) -> list[str]:
    """`compare` of `run_streams`' output (streams, files) with the saved reference."""
    streams, files = run
    info = json.loads(REF_JSON.read_text())
    got = {f"{name}|{k}": v for name, a in streams.items() for k, v in a.items()}
    with np.load(REF_NPZ) as saved:
        bad = compare(dict(saved), got, exact)
    for name, fs in files.items():
        for f, text in fs.items():
            a, b = json.loads(text), json.loads(info["files"][name][f])
            bad += [f"{name}/{f}{m}" for m in (([] if a == b else [": differs"]) if exact else close_json(a, b))]
    return bad


def spread(tmp: Path) -> dict:
    """max over float arrays of |run 0 - reference| / max|reference| for the TDIL stream trained
    as run 0 of a 2-seed program (vmap turns its matmuls into batched ones, which sum in another
    order: the same math, rounded differently, as on another CPU). Integers must still match."""
    from tdil_jax import demos
    from tdil_jax.run import sweep
    from tdil_jax.io.checkpoint import Checkpointer
    from tdil_jax.envs import make_env
    from tdil_jax.agent.tdil import make_tdil_trainer

    info = json.loads(REF_JSON.read_text())
    cfg = configs(info["configs"])["tdil+bc"]
    demo = demos.load(DEMO, cfg.num_demos, obs_size=2, action_size=2)
    sweep.run_sweep(cfg, tmp / "two", seeds=2, quiet=True, env_and_demo=(make_env(cfg.env), demo))
    like = jax.eval_shape(make_tdil_trainer(cfg, demo).init, jax.random.PRNGKey(0))
    ck = Checkpointer(tmp / "two" / "run0" / "checkpoints")
    state = ck.restore(None, like)
    ck.close()
    got = {f"tdil+bc|{k}": v for k, v in flat("state", state).items()}
    with np.load(REF_NPZ) as saved:
        want = {k: saved[k] for k in got}
    rel, exact_ints = 0.0, True
    for k, w in want.items():
        g = np.asarray(got[k])
        if np.issubdtype(w.dtype, np.floating) and w.size:
            rel = max(rel, float(np.max(np.abs(g.astype(np.float64) - w)) / max(float(np.max(np.abs(w))), 1e-30)))
        elif not np.array_equal(g, w):
            exact_ints = False
    return {"vmapped_run0_vs_single": rel, "integers_equal": exact_ints,
            "arrays_differing_in_bits": int(sum(not np.array_equal(np.asarray(got[k]), w) for k, w in want.items()))}


def _mutate(name: str):
    """Monkeypatches one deliberate change of the math (for `--mutation`)."""
    from tdil_jax.agent import sac as sac_lib

    if name == "bc_sign":  # the BC loss's sign flipped: the actor is pushed away from the demo
        orig = sac_lib.SAC.bc_loss
        sac_lib.SAC.bc_loss = lambda self, p, o, a, w: (lambda l, m: (-l, m))(*orig(self, p, o, a, w))
    elif name == "no_expert_critic":  # docs/DESIGN.md §7 step 6 dropped
        import dataclasses

        global configs
        base = configs
        configs = lambda saved=None: {k: dataclasses.replace(c, expert_critic_step=False) if k != "sac" else c
                                      for k, c in base(saved).items()}
    else:
        raise SystemExit(f"unknown mutation {name!r}; known: bc_sign, no_expert_critic")


def main(argv=None) -> int:
    import platform_ref

    p = platform_ref.reference_parser(__doc__, ("bc_sign", "no_expert_critic"),
                                      "measure the rounding spread between two reduction orders of the "
                                      "same math (the portable bound's basis); print it as JSON")
    args = p.parse_args(argv)
    if args.spread:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(spread(Path(tmp)), indent=1))
        return 0
    if args.check or args.mutation:
        if args.mutation:
            _mutate(args.mutation)
        saved = json.loads(REF_JSON.read_text()).get("platform")
        exact = platform_ref.same_platform(saved)
        with tempfile.TemporaryDirectory() as tmp:
            bad = check(Path(tmp), exact)
        how = "bit for bit" if exact else f"portable bound ({platform_ref.mismatch(saved)})"
        print(f"streams vs the reference, {how}: {len(bad)} problems" + "".join(f"\n  {m}" for m in bad[:12]),
              file=sys.stderr)
        return 1 if bad else 0
    DATA.mkdir(exist_ok=True)
    if not DEMO.exists():
        make_demo(DEMO)
    cfgs = configs()
    with tempfile.TemporaryDirectory() as tmp:
        streams, files = run_streams(cfgs, Path(tmp))
    np.savez_compressed(REF_NPZ, **{f"{name}|{k}": v for name, a in streams.items() for k, v in a.items()})
    REF_JSON.write_text(json.dumps({"configs": {k: c.to_dict() for k, c in cfgs.items()}, "files": files,
                                    "platform": platform_ref.fingerprint()}, indent=2, sort_keys=True) + "\n")
    n = sum(len(a) for a in streams.values())
    print(f"wrote {REF_NPZ} ({n} arrays, {REF_NPZ.stat().st_size} bytes) and {REF_JSON}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    sys.exit(main())
