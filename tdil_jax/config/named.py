"""The named configs: the repository's configs/ folder of YAML overrides (`--config NAME`;
`reference` is the authors' setting) and how a `--config` argument resolves to a file."""

from __future__ import annotations

from pathlib import Path

from tdil_jax.config.validation import ConfigError

# the repository's configs/ folder (beside the package in a clone or an editable install)
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"


def named_configs() -> list[str]:
    """Names of the YAML configs in the repository's configs/ (`--config NAME`)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def resolve_config(name_or_path: str) -> tuple[str, Path]:
    """(preset name, YAML path) of `--config`: an existing file is used as given (its name is
    the path); otherwise a shipped name, e.g. 'reference' -> configs/reference.yaml."""
    p = Path(name_or_path)
    if p.is_file():
        return str(name_or_path), p
    names = ", ".join(named_configs())
    if p.name != str(name_or_path) or p.suffix in (".yaml", ".yml"):
        raise ConfigError(f"config file {str(p)!r} does not exist; pass a YAML file or a shipped "
                          f"config name ({names})")
    shipped = CONFIG_DIR / f"{name_or_path}.yaml"
    if not shipped.is_file():
        raise ConfigError(f"unknown config name {str(name_or_path)!r}; in {CONFIG_DIR}: {names or 'none'} "
                          f"(or pass a YAML file)")
    return str(name_or_path), shipped
