"""Robust evaluation (tdil_jax.envs.protocols): perturbed protocols beside the nominal evaluation,
from the same reset keys, through eval rows, report.json, the sweep table, evaluate and report."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tdil_jax.envs import protocols
from tdil_jax import report
from tdil_jax.run import results
from tdil_jax.config import ConfigError, make_config
from tdil_jax.envs import make_env
from tdil_jax.run.metrics import eval_row
from tdil_jax.agent.rollout import make_evaluator, protocol_envs

from conftest import tiny_cli


def test_protocols_parse_and_refuse_in_one_line():
    assert protocols.parse("random_start:20") == protocols.Protocol("random_start", 20.0)
    assert [p.name for p in protocols.parse_all(["random_start:20", "reset_noise:0.05"])] == \
        ["random_start_20", "reset_noise_0.05"]
    assert protocols.parse("reset_noise:0.05").spec == "reset_noise:0.05"
    for bad, msg in (("jitter:3", "unknown kind 'jitter'"), ("random_start", "unknown kind"),
                     ("random_start:2.5", "whole number"), ("random_start:0", "whole number"),
                     ("reset_noise:-1", "positive"), ("reset_noise:x", "not a number")):
        with pytest.raises(protocols.ProtocolError, match=msg):
            protocols.parse(bad)
    with pytest.raises(protocols.ProtocolError, match="below episode_length"):
        protocols.parse("random_start:50", episode_length=50)
    with pytest.raises(protocols.ProtocolError, match="repeats"):
        protocols.parse_all(["random_start:3", "random_start:3"])


def test_config_validates_protocols_against_the_env():
    assert make_config("hopper").eval_protocols == ("random_start:20", "reset_noise:0.05")
    assert make_config("point").eval_protocols == ()
    with pytest.raises(ConfigError, match="eval_protocols.*unknown kind"):
        make_config("point", {"eval_protocols": "shake:1"})
    with pytest.raises(ConfigError, match="door has no reset-noise scale"):
        make_config("door", {"eval_protocols": "reset_noise:0.1"})
    assert make_config("point", {"eval_protocols": "random_start:3,reset_noise:0.2"}).eval_protocols == \
        ("random_start:3", "reset_noise:0.2")


def test_reset_noise_draws_the_nominal_uniforms_rescaled():
    """The same key gives the same uniform draws at another scale (point: within s of (-0.5, -0.5);
    brax's MJX envs likewise scale their uniforms by reset_noise_scale)."""
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    nominal = jax.vmap(make_env("point").reset)(keys).obs
    wide = jax.vmap(make_env("point", reset_noise_scale=0.1).reset)(keys).obs
    np.testing.assert_allclose(wide, -0.5 + (nominal + 0.5) * 0.2, atol=1e-6)


@pytest.fixture(scope="module")
def point_eval():
    """An evaluator on point with a fixed linear policy, with and without protocols."""
    env = make_env("point")
    policy = lambda p, obs: jnp.clip(p * (jnp.asarray([1.0, 1.0]) - obs), -1.0, 1.0)
    ps = protocols.parse_all(["random_start:4", "reset_noise:0.5", "reset_noise:0.05"], 20)
    plain = jax.jit(make_evaluator(env, 3, 20, policy))
    robust = jax.jit(make_evaluator(env, 3, 20, policy, protocols=ps, reset_envs=protocol_envs(make_config("point"), ps)))
    return plain, robust


def test_protocols_leave_the_nominal_episodes_alone_and_share_their_resets(point_eval):
    plain, robust = point_eval
    key = jax.random.PRNGKey(7)
    a, b = jax.device_get(plain(jnp.float32(3.0), key)), jax.device_get(robust(jnp.float32(3.0), key))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])          # the nominal part is unchanged
    # point's own scale is 0.5: that protocol is the nominal evaluation exactly
    np.testing.assert_array_equal(b["reset_noise_0.5/return"], b["return"])
    assert not np.allclose(b["reset_noise_0.05/return"], b["return"])
    assert not np.allclose(b["random_start_4/return"], b["return"])
    np.testing.assert_array_equal(b["random_start_4/length"], b["length"])
    row = eval_row(b, demo_return=-10.0)
    for name in ("random_start_4", "reset_noise_0.05"):
        assert row[f"eval/{name}/return"] == pytest.approx(float(np.mean(b[f"{name}/return"])))
        assert row[f"eval/{name}/normalized_return"] == pytest.approx(row[f"eval/{name}/return"] / -10.0)


def test_results_table_and_report_have_a_column_per_protocol(tmp_path):
    """The program's table (and report.json's runs) and the paper report's robust table, from eval rows."""
    def rows(run, base):
        return [{"seed": run, "env_steps": s, "eval/return": base + s, "eval/relative_reward": 0.5,
                 "eval/random_start_20/return": (base + s) / 2, "eval/reset_noise_0.05/return": base}
                for s in (10, 20)]
    runs = [{"run": i, "seed": i, "seed_index": i, "value": None} for i in range(2)]
    ev = rows(0, 100.0) + rows(1, 200.0)
    entries = results.entries_from_rows(ev, runs, 100.0)
    table = results.summarize(entries, None)
    rs = table[0]["robust"]["random_start_20"]["final_normalized"]
    assert rs["mean"] == pytest.approx(np.mean([(120 / 2) / 100, (220 / 2) / 100]))
    text = results.format_table(table, None)
    assert "random_start_20" in text.splitlines()[0] and "reset_noise_0.05" in text.splitlines()[0]
    d = tmp_path / "mine" / "point" / "prog"
    d.mkdir(parents=True)
    (d / "report.json").write_text(json.dumps({"runs": entries, "demo_return": 100.0, "env_steps": 20, "seeds": 2,
                                                "preset": "default"}))
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in ev))
    md = report.render(tmp_path / "mine")
    robust = md.split("Robust evaluation", 1)[1]
    header = next(l for l in robust.splitlines() if l.startswith("| env"))
    assert header == "| env | method | nominal | random_start_20 | reset_noise_0.05 |"
    line = next(l for l in robust.splitlines() if l.startswith("| point"))
    assert line.split(" | ")[3] == "0.850 ± 0.250"    # oracle models (s=20) under random_start_20: 0.6, 1.1
    # the report's curves: a panel for the nominal return and one beside it per protocol
    from matplotlib.image import imread
    norm = [{**r, **{k.replace("/return", "/normalized_return"): v / 100 for k, v in r.items() if k.endswith("/return")}}
            for r in ev]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in norm))
    (png,) = report.plot(tmp_path / "mine")
    img = imread(png)
    assert img.shape[1] > 3 * img.shape[0]   # three panels side by side (one alone: 7 x 3.8 in)


def test_cli_run_summary_evaluate_and_refusals(tmp_path, point_demo_path, capsys):
    """A run's report.json holds each protocol's return of the selected models; evaluate runs
    the run's protocols by default, others with --protocols, none with 'none'; a bad protocol is
    one line and exit 2. The run is multi-step, so `evaluate --which blind` also shows that
    evaluate rebuilds its K-head discriminator through the training factory."""
    from tdil_jax import evaluate, train

    out = tmp_path / "run"
    head = ["--env", "point", "--demo", str(point_demo_path), "--steps", "328", "--quiet"]
    # a multi-step run (a K-head D): evaluate must rebuild D as training did (issue 31)
    assert train.main([*head, "--out", str(out), *tiny_cli(eval_protocols="random_start:3,reset_noise:0.2",
                                                           multistep_ks="1,2")]) == 0
    s = json.loads((out / "report.json").read_text())
    (entry,) = s["runs"]
    assert set(entry["robust"]) == {"random_start_3", "reset_noise_0.2"}
    rows = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    last = [r for r in rows if "eval/return" in r][-1]
    assert entry["robust"]["random_start_3"]["final_return"] == last["eval/random_start_3/return"]
    assert entry["robust"]["random_start_3"]["final_normalized"] == pytest.approx(
        last["eval/random_start_3/return"] / s["demo_return"])
    res = tmp_path / "ev.json"
    assert evaluate.main([str(out), "--episodes", "2", "--which", "blind", "--json", str(res)]) == 0
    assert np.isfinite(json.loads(res.read_text())["relative_reward"])
    assert evaluate.main([str(out), "--episodes", "2", "--json", str(res)]) == 0
    assert set(json.loads(res.read_text())["protocols"]) == {"random_start_3", "reset_noise_0.2"}
    assert evaluate.main([str(out), "--episodes", "2", "--protocols", "none", "--json", str(res)]) == 0
    assert "protocols" not in json.loads(res.read_text())
    assert evaluate.main([str(out), "--episodes", "2", "--protocols", "random_start:5", "--json", str(res)]) == 0
    assert list(json.loads(res.read_text())["protocols"]) == ["random_start_5"]
    capsys.readouterr()
    assert evaluate.main([str(out), "--protocols", "wobble:2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown kind 'wobble'" in err[0]
    assert train.main([*head, "--out", str(tmp_path / "bad"), *tiny_cli(eval_protocols="random_start:99")]) == 2
    assert not (tmp_path / "bad").exists()
