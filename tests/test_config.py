import dataclasses

import pytest

from tdil_jax.run import cli
from tdil_jax.config import PRESETS, Config, ConfigError, coerce, load_yaml, make_config


@pytest.mark.parametrize("field,value,match", [
    ("total_env_steps", 0, "positive integer"), ("batch_size", -1, "positive integer"),
    ("num_envs", 0, "positive integer"), ("buffer_size", 0, "positive integer"),
    ("alpha_pos", 1.0, r"\(0, 1\)"), ("alpha_pos", 0.0, r"\(0, 1\)"), ("beta", 1.5, r"\[0, 1\]"),
    ("variant", "tdil+gail", "known: tdil\\+bc"), ("env", "hoper", "known: hopper"),
    ("num_demos", 4, "1, 2 or 3"), ("reward_path", "fast", "faithful"),
])
def test_bad_values_name_field_and_fix(field, value, match):
    with pytest.raises(ConfigError, match=match) as e:
        dataclasses.replace(make_config("point"), **{field: value})
    assert field in str(e.value) and "\n" not in str(e.value)


def test_presets_and_variant_defaults():
    h = make_config("hopper")
    assert (h.num_envs, h.batch_size, h.updates_per_iteration) == (128, 512, 64)
    assert h.effective_beta == 0.0 and h.effective_bc_weight == 1.0
    irl = dataclasses.replace(h, variant="tdil+irl")
    assert irl.effective_beta == 0.9 and irl.effective_bc_weight == 0.0
    assert Config().hidden_sizes == (256, 256, 256) and Config().disc_tau == 1e-4


def test_updates_must_be_whole_per_iteration():
    with pytest.raises(ConfigError, match="whole number"):
        make_config("point", {"num_envs": 3, "updates_per_env_step": 0.5})


def test_coerce_and_yaml(tmp_path):
    assert coerce("hidden_sizes", "64,64") == (64, 64) and coerce("hard_negatives", "false") is False
    with pytest.raises(ConfigError, match="not a valid int"):
        coerce("batch_size", "lots")
    with pytest.raises(ConfigError, match="unknown config field 'bach_size'"):
        coerce("bach_size", 3)
    p = tmp_path / "o.yaml"
    p.write_text("batch_size: 128\nbeta: 0.5\n")
    assert load_yaml(p) == {"batch_size": 128, "beta": 0.5}
    p.write_text("batch_size: [1, 2]\n")
    with pytest.raises(ConfigError, match="batch_size"):
        load_yaml(p)


def test_shipped_yaml_configs_load():
    from tdil_jax.config import CONFIG_DIR, named_configs

    assert {"reference", "hopper_fast"} <= set(named_configs())
    for name in named_configs():
        overrides = load_yaml(CONFIG_DIR / f"{name}.yaml")
        make_config(overrides.pop("env", "hopper"), overrides)


MJX = ("hopper", "walker2d", "halfcheetah", "ant", "humanoid")


def _cli_config(argv):
    import argparse

    p = argparse.ArgumentParser()
    cli.add_config_args(p)
    return cli.config_from_args(p.parse_args(argv)), p.format_help()


def test_reference_is_the_authors_setting_in_full_on_every_task():
    """--config reference: 1 env, 1 update per env step, batch 256, warm-up 2000, critic tau
    1e-4, done ignored in bootstrapping (bootstrap_terminal), 3M steps, faithful per-batch
    reward, and the defaults of docs/DESIGN.md for the rest; no field left to the env's fast preset."""
    cfgs = {env: _cli_config(["--env", env, "--config", "reference"])[0] for env in MJX}
    for env, c in cfgs.items():
        assert c.preset == "reference" and c.env == env
        assert (c.num_envs, c.updates_per_iteration, c.batch_size, c.warmup_steps) == (1, 1, 256, 2000)
        assert (c.tau, c.bootstrap_terminal, c.total_env_steps) == (1e-4, True, 3_000_000)
        assert (c.reward_path, c.relabel_every, c.buffer_size, c.gamma) == ("faithful", 0, 1_000_000, 0.99)
        assert c.hidden_sizes == c.disc_hidden_sizes == (256, 256, 256)
        assert (c.actor_lr, c.critic_lr, c.disc_lr, c.alpha_pos, c.disc_tau) == (3e-4, 3e-4, 3e-4, 0.99, 1e-4)
        # the robust evaluation protocols scale with each env's own reset noise (PRESETS)
        same = {k: v for k, v in c.to_dict().items() if k not in ("env", "eval_protocols")}
        assert same == {k: v for k, v in cfgs["hopper"].to_dict().items() if k not in ("env", "eval_protocols")}
        assert c.eval_protocols == PRESETS[env]["eval_protocols"]
    fast = make_config("hopper")
    assert fast.preset == "default" and fast.num_envs == 128  # the fast preset stays the default


def test_config_flag_names_and_files(tmp_path):
    c, help_text = _cli_config(["--env", "point"])
    assert c.preset == "default"
    assert "reference" in help_text and "hopper_fast" in help_text   # --help lists the names
    assert _cli_config(["--env", "hopper", "--cpu"])[0].preset == "cpu"
    # without an accelerator (this suite's CPU) the MuJoCo tasks default to the CPU preset;
    # --gpu-preset keeps the GPU-sized one; the cheap probe envs keep their own preset
    assert _cli_config(["--env", "hopper"])[0].preset == "cpu"
    c = _cli_config(["--env", "hopper", "--gpu-preset"])[0]
    assert (c.preset, c.num_envs) == ("default", 128)
    with pytest.raises(cli.UsageError, match="--cpu and --gpu-preset"):
        _cli_config(["--env", "hopper", "--cpu", "--gpu-preset"])
    assert _cli_config(["--env", "hopper", "--cpu", "--config", "reference"])[0].preset == "cpu+reference"
    c, _ = _cli_config(["--env", "hopper", "--config", "hopper_fast", "--set", "batch_size=256"])
    assert (c.preset, c.reward_path, c.batch_size) == ("hopper_fast", "split_bf16", 256)
    y = tmp_path / "mine.yaml"
    y.write_text("batch_size: 128\n")
    c, _ = _cli_config(["--env", "point", "--config", str(y)])
    assert (c.preset, c.batch_size) == (str(y), 128)
    for bad, match in (("nope", "unknown config name 'nope'; in .*configs: .*reference"),
                       (str(tmp_path / "nope.yaml"), "does not exist")):
        with pytest.raises(ConfigError, match=match):
            _cli_config(["--env", "point", "--config", bad])


def test_cpu_default_is_the_measured_tdil_bc_setting():
    """On a CPU, `python -m tdil_jax.train --env hopper` is the setting of the committed hopper
    long run (issue 44, point 3) in every field that shapes learning; its TDIL levers go to
    TDIL+BC alone, yield to --set, and never to a named --config."""
    import json
    from pathlib import Path

    from tdil_jax.config.presets import CPU_TDIL_BC

    run = Path(__file__).resolve().parents[1] / "bench/results/hopper_long/hopper/tdil_ae/config.json"
    measured = json.loads(run.read_text())["config"]
    c = _cli_config(["--env", "hopper"])[0].to_dict()
    bookkeeping = {"total_env_steps", "preset", "checkpoint_every", "keep_checkpoints", "checkpoint_buffer",
                   "num_seeds", "seed", "eval_protocols"}
    differ = {k: (c[k], measured[k]) for k in c if k in measured and k not in bookkeeping and c[k] != measured[k]}
    assert not differ, differ
    for argv in (["--set", "algo=bc"], ["--set", "variant=tdil+irl"], ["--cpu", "--config", "reference"]):
        other = _cli_config(["--env", "hopper", *argv])[0]
        assert all(getattr(other, k) != v for k, v in CPU_TDIL_BC.items()), argv
    c = _cli_config(["--env", "hopper", "--set", "q_norm=0", "--set", "actor_states=agent"])[0]
    assert (c.q_norm, c.actor_states, c.q_start, c.critic_layer_norm) == (0.0, "agent", 10_000, True)
