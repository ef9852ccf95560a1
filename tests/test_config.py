import dataclasses

import pytest

from tdil_jax.config import Config, ConfigError, coerce, load_yaml, make_config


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
    from pathlib import Path

    for f in sorted((Path(__file__).parents[1] / "configs").glob("*.yaml")):
        overrides = load_yaml(f)
        make_config(overrides.pop("env", "hopper"), overrides)
