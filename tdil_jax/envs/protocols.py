"""Perturbed evaluation protocols: how robust a policy is once its start is pushed off the demo.

A protocol is written `KIND:VALUE` (config `eval_protocols`, `evaluate --protocols`):
  random_start:K   the first K steps of every episode take uniform random actions in [-1, 1]
                   (the authors' `--ood` flag uses 5), then the policy acts;
  reset_noise:S    the env resets with noise scale S (brax's `reset_noise_scale`: qpos and
                   qvel drawn S-wide around the initial pose; hopper's own scale is 5e-3).
Each protocol runs the nominal evaluation's episodes with the same reset keys (the same
uniform draws, scaled; the same random-action stream), so protocols compare episode by
episode with the nominal one. Their metrics are `eval/<name>/return` and so on, with
`name` = KIND_VALUE (`random_start_20`, `reset_noise_0.05`); model selection stays on the
nominal evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

KINDS = ("random_start", "reset_noise")


class Protocol(NamedTuple):
    kind: str      # one of KINDS
    value: float   # K (random_start, an integer) or S (reset_noise)

    @property
    def name(self) -> str:
        """The metrics name: `random_start_20`, `reset_noise_0.05`."""
        v = int(self.value) if self.kind == "random_start" else self.value
        return f"{self.kind}_{v:g}" if isinstance(v, float) else f"{self.kind}_{v}"

    @property
    def spec(self) -> str:
        """The way it is written in a config: `random_start:20`."""
        v = int(self.value) if self.kind == "random_start" else self.value
        return f"{self.kind}:{v:g}" if isinstance(v, float) else f"{self.kind}:{v}"


class ProtocolError(ValueError):
    """A protocol string is malformed; the message says how to write one."""


def parse(spec: str, episode_length: int | None = None) -> Protocol:
    """`KIND:VALUE` -> Protocol, or ProtocolError naming the problem and the form."""
    form = "write KIND:VALUE, e.g. random_start:20 or reset_noise:0.05"
    kind, sep, value = str(spec).partition(":")
    kind = kind.strip()
    if not sep or kind not in KINDS:
        raise ProtocolError(f"evaluation protocol {spec!r}: unknown kind {kind!r} (known: {', '.join(KINDS)}); {form}")
    try:
        v = float(value)
    except ValueError:
        raise ProtocolError(f"evaluation protocol {spec!r}: {value!r} is not a number; {form}") from None
    if kind == "random_start":
        if not v.is_integer() or v < 1:
            raise ProtocolError(f"evaluation protocol {spec!r}: K must be a whole number >= 1")
        if episode_length is not None and v >= episode_length:
            raise ProtocolError(f"evaluation protocol {spec!r}: K must be below episode_length ({episode_length})")
    elif not (v > 0 and v != float("inf")):
        raise ProtocolError(f"evaluation protocol {spec!r}: the noise scale must be a positive number")
    return Protocol(kind, v)


def parse_all(specs, episode_length: int | None = None) -> tuple[Protocol, ...]:
    """Every protocol of `specs` (strings), refusing repeats."""
    out = tuple(parse(s, episode_length) for s in specs)
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        raise ProtocolError(f"evaluation protocols {', '.join(map(str, specs))}: a protocol repeats")
    return out


def metric_names(row_keys) -> list[str]:
    """The protocol names present in an evaluation row (`eval/<name>/return`), in order."""
    out = []
    for k in row_keys:
        parts = k.split("/")
        if (len(parts) == 3 and parts[0] == "eval" and parts[2] == "return"
                and parts[1].startswith(tuple(f"{kind}_" for kind in KINDS)) and parts[1] not in out):
            out.append(parts[1])
    return out
