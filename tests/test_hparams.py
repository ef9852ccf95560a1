"""Settings declared once (issue 18): every dynamic Config field is declared in config.py as a
coefficient of `TrainState.hparams`, a learning rate in an optimiser state, or refused with a
reason; each learner's compiled program reads exactly the declared ones from the state and
bakes none of them in."""

import dataclasses
import re

import jax
import numpy as np
import pytest
from jax._src.interpreters import partial_eval as pe

from tdil_jax.config import algorithms, hparams
from tdil_jax import config, demos
from tdil_jax.run import sweep_spec
from tdil_jax.config.algorithms import make_trainer
from tdil_jax.config import LEARNERS, Config, ConfigError
from tdil_jax.agent.trainer import make_sac_trainer

from conftest import tiny_tdil

# every switch on, so every declared setting of the learner is in its program
ALL_ON = {"sac": {}, "tdil": dict(beta=0.5, multistep_ks=(1, 2), q_norm=2.5, relative_reward=1.0, fixed_alpha=0.1,
                           q_start=3.0, q_start_entropy=1.0, bc_own_optimizer=True),
          "bc": {}, "gail": {}, "pwil": {}}


def test_every_dynamic_field_is_declared_once():
    dyn = hparams.dynamic_fields()
    assert set(dyn) == {f.name for f in dataclasses.fields(Config) if not f.metadata["static"]}
    for name, f in dyn.items():
        m = f.metadata
        assert m["sweep"] in ("hparam", "lr", None), name
        if m["sweep"] is None:        # refused, with the reason the sweep prints
            assert m["why"], name
            with pytest.raises(ConfigError, match=re.escape(f"cannot sweep '{name}': {m['why']}")):
                sweep_spec.check_sweepable(name)
            continue
        sweep_spec.check_sweepable(name)
        assert m["reads"] and set(m["reads"]) <= set(LEARNERS), name
        assert m["value"] is None or hasattr(Config(), m["value"]), name
        assert m["when"] is None or (hasattr(Config(), m["when"][0]) and m["when"][1]), name
    # the sweep's tables are the declarations, not copies of them
    assert sweep_spec.SWEEPABLE == tuple(n for n in dyn if dyn[n].metadata["sweep"] is not None)
    assert set(sweep_spec.SWEEPABLE) == set(hparams.of_kind("hparam")) | set(hparams.of_kind("lr"))
    for algo in algorithms.BUILTIN:
        assert hparams.sweepable(algo) == tuple(n for n in sweep_spec.SWEEPABLE if algo in dyn[n].metadata["reads"])
    # `reads` and `when` decide per config: BC reads no SAC coefficient; GAIL always has its optimiser
    with pytest.raises(ConfigError, match="--algo bc"):
        sweep_spec.sweep_config(tiny_tdil(algo="bc"), "gamma", [0.9])
    assert sweep_spec.sweep_config(tiny_tdil(algo="gail"), "gail_lr", [1e-3, 1e-4]).algo == "gail"
    with pytest.raises(ConfigError, match="no GAIL discriminator"):
        sweep_spec.sweep_config(tiny_tdil(), "gail_lr", [1e-3])
    with pytest.raises(TypeError, match="_hp, _lr or _fixed"):   # a new dynamic field must say which
        config._f(1.0, "an undeclared dynamic setting")
    for f in dataclasses.fields(Config):
        if f.metadata["static"]:
            with pytest.raises(ConfigError, match="static"):
                sweep_spec.check_sweepable(f.name)


def _trainer(learner, demo):
    cfg = tiny_tdil(algo="tdil" if learner == "sac" else learner, chunk_env_steps=8, eval_every=8,
                    **ALL_ON[learner])
    return make_sac_trainer(cfg) if learner == "sac" else make_trainer(cfg, demo)


def _halved(cfg, learner):
    """`cfg` with every setting `learner` may sweep at half the value its program reads."""
    new = {}
    for name in hparams.sweepable(learner):
        v = getattr(cfg, hparams.declaration(name)["value"] or name)
        new[name] = tuple(x / 2 for x in v) if isinstance(v, tuple) else v / 2
    return dataclasses.replace(cfg, **new)


def _is_setting(path) -> bool:
    s = jax.tree_util.keystr(path)
    return s.startswith(".hparams") or s.endswith(".hyperparams['learning_rate']")


@pytest.mark.parametrize("learner", LEARNERS)
def test_the_program_reads_exactly_the_declared_settings(learner, point_demo_path):
    demo = demos.load(point_demo_path, 1, obs_size=2, action_size=2)
    tr = _trainer(learner, demo)
    cfg, state = tr.cfg, jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    reads = set(hparams.sweepable(learner))
    # the Hparams hold every coefficient the learner reads (all switches on), nothing else;
    # every learning rate it reads has its optimiser state in the train state
    assert set(state.hparams) == reads & set(hparams.of_kind("hparam"))
    lr_paths = hparams.lr_state_paths(state)
    assert reads & set(hparams.of_kind("lr")) <= set(lr_paths)
    # ... and the compiled chunk uses each of them (and no learning rate it does not declare)
    closed = jax.make_jaxpr(tr.train_chunk)(state)
    outs = jax.tree_util.tree_flatten_with_path(jax.eval_shape(tr.train_chunk, state))[0]  # (state, metrics)
    _, used = pe.dce_jaxpr(closed.jaxpr, [not (p[0].idx == 0 and _is_setting(p[1:])) for p, _ in outs])
    ins = [p for p, _ in jax.tree_util.tree_flatten_with_path(state)[0]]
    assert len(ins) == len(used)
    used_paths = {jax.tree_util.keystr(p) for p, u in zip(ins, used) if u}
    for name in state.hparams:
        assert f".hparams['{name}']" in used_paths, f"{learner} never reads hparams['{name}']"
    for name, path in lr_paths.items():
        key = "." + ".".join(path) + ".hyperparams['learning_rate']"
        assert (key in used_paths) == (name in reads), (learner, name)
    # no sweepable value is baked in: the chunk's program is the same at other values
    tr2 = make_sac_trainer(_halved(cfg, learner)) if learner == "sac" else make_trainer(_halved(cfg, learner), demo)
    state2 = jax.eval_shape(tr2.init, jax.random.PRNGKey(0))
    closed2 = jax.make_jaxpr(tr2.train_chunk)(state2)
    assert str(closed2.jaxpr) == str(closed.jaxpr), f"{learner}: a dynamic setting is a constant of the program"
    assert len(closed2.consts) == len(closed.consts)
    for a, b in zip(closed.consts, closed2.consts):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    h1, h2 = hparams.build(cfg, learner), hparams.build(tr2.cfg, learner)
    assert all(not np.array_equal(h1[n], h2[n]) for n in h1)   # the values did change
