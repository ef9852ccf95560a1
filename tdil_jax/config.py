"""Run configuration: one frozen, validated dataclass shared by the CLIs and notebooks.

Presets per environment live in code (`PRESETS`: the fast default); YAML files only
override fields. Named configs are the repository's `configs/NAME.yaml`
(`--config reference`: the authors' setting); `Config.preset` records which one a run used.
Every field is documented where it is declared. Fields marked ``static`` fix shapes or loop
lengths (they change the compiled program). Every other field is declared, once, with how a
run reads it, which is also how one program varies it per run (tdil_jax/hparams.py derives
the rest from these declarations):
  _hp     a coefficient the compiled program reads from `TrainState.hparams`, for the
          learners named in `reads`
  _lr     a learning rate, held in its optimiser's state (`hparams.opt_state_of`)
  _fixed  a number one program cannot vary per run, with the reason
Adding a sweepable coefficient is one `_hp(...)` line here and a `hp["name"]` read in the
learner.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any, Mapping

VARIANTS = ("tdil+bc", "tdil+irl", "tdil")
ALGOS = ("tdil", "bc", "gail", "pwil")
REWARD_PATHS = ("faithful", "split", "split_bf16")   # how R_TDIL is computed (tdil_jax.rewards, DESIGN.md §3)
# the learners a run's program can be: an algorithm, or plain SAC on the env's reward (experts)
LEARNERS = ("sac", *ALGOS)
_SAC = ("sac", "tdil", "gail", "pwil")   # the learners that train SAC's critic and temperature


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field and the fix."""


def _f(default, doc: str, static: bool = False, **dynamic):
    if not static and "sweep" not in dynamic:
        raise TypeError("declare a dynamic Config field with _hp, _lr or _fixed (how a run reads it)")
    return dataclasses.field(default=default, metadata={"doc": doc, "static": static, **dynamic})


def _hp(default, doc: str, reads: tuple[str, ...], *, value: str | None = None,
        when: tuple[str, str] | None = None, switch: bool = False):
    """A dynamic coefficient: a float32 leaf of `TrainState.hparams` (keyed by the field's name)
    for each learner in `reads`, holding the field's value or that of the Config property
    `value`; only when the Config attribute `when[0]` is truthy (`when[1]` says what is
    missing otherwise). `switch`: a value > 0 puts a part into the program, so a sweep builds
    it with the largest value."""
    return _f(default, doc, sweep="hparam", reads=reads, value=value, when=when, switch=switch)


def _lr(default, doc: str, reads: tuple[str, ...], *, when: tuple[str, str] | None = None):
    """A dynamic learning rate (Adam): it lives in its optimiser's optax state, the train-state
    field declared `hparams.opt_state_of(<this field>)`; `reads` and `when` as in `_hp`."""
    return _f(default, doc, sweep="lr", reads=reads, value=None, when=when, switch=False)


def _fixed(default, doc: str, why: str):
    """A plain number that one program cannot vary per run; `why` ends the refusal
    "cannot sweep 'FIELD': ..." ."""
    return _f(default, doc, sweep=None, why=why)


_SEPARATE = "run each value as a separate program instead (see launch/static_sweep.sh)"


@dataclasses.dataclass(frozen=True)
class Config:
    """Every setting of a run. Change with `dataclasses.replace` (re-validates)."""

    # --- run -------------------------------------------------------------------------
    env: str = _f("hopper", "environment name (see tdil_jax.envs.KNOWN_ENVS)", static=True)
    preset: str = _f("default", "the named setting the run started from: 'default' (the env's preset "
                     "in PRESETS, the fast one), 'cpu' (--cpu), a shipped config name (--config "
                     "reference) or a YAML path ('cpu+NAME' for both); recorded only, it changes nothing",
                     static=True)
    seed: int = _fixed(0, "root seed; every random stream of the run derives from it",
                       why="use --seeds N (one program, seeds --seed .. --seed + N-1)")
    total_env_steps: int = _f(1_000_000, "environment steps in all, warm-up included", static=True)
    num_envs: int = _f(1, "parallel environments stepped per iteration", static=True)
    updates_per_env_step: float = _f(
        1.0, "gradient updates per environment step; x num_envs must be a whole number", static=True)
    chunk_env_steps: int = _f(
        10_000, "environment steps per jitted chunk (one lax.scan); logging happens between chunks",
        static=True)
    eval_every: int = _f(10_000, "environment steps between evaluations (multiple of chunk_env_steps)",
                         static=True)
    eval_episodes: int = _f(10, "deterministic evaluation episodes (run in parallel)", static=True)
    eval_random_steps: int = _f(
        0, "uniform random actions at the start of each evaluation episode (the paper's Adroit "
        "protocol: 5)", static=True)
    eval_protocols: tuple[str, ...] = _f(
        (), "perturbed evaluations run beside the nominal one at every eval (tdil_jax.protocols): "
        "random_start:K (K uniform random first actions) and reset_noise:S (reset noise scale S), "
        "e.g. random_start:20,reset_noise:0.05; the MuJoCo presets set two. Selection stays nominal",
        static=True)
    episode_length: int = _f(1000, "steps before an episode is truncated", static=True)
    warmup_steps: int = _f(2000, "environment steps from the untrained stochastic policy before updates",
                           static=True)
    checkpoint_every: int = _f(100_000, "environment steps between full-state checkpoints", static=True)
    keep_checkpoints: int = _f(3, "how many full-state checkpoints to keep", static=True)
    checkpoint_buffer: bool = _f(True, "include the replay buffer in full-state checkpoints (exact "
                                 "resume); without it a resumed run refills it with a warm-up", static=True)
    # --- SAC (docs/DESIGN.md §6) -----------------------------------------------------------------
    hidden_sizes: tuple[int, ...] = _f((256, 256, 256), "hidden layers of actor and critics", static=True)
    batch_size: int = _f(256, "SAC batch size (agent and expert batches alike)", static=True)
    buffer_size: int = _f(1_000_000, "replay buffer capacity (FIFO)", static=True)
    gamma: float = _hp(0.99, "discount", _SAC)
    actor_lr: float = _lr(3e-4, "actor learning rate (Adam)", LEARNERS)
    critic_lr: float = _lr(3e-4, "critic learning rate (Adam)", _SAC)
    alpha_lr: float = _lr(3e-4, "entropy temperature learning rate (Adam)", _SAC)
    tau: float = _hp(0.005, "critic Polyak rate; the reference code used 1e-4", _SAC)
    init_alpha: float = _fixed(1.0, "initial entropy temperature",
                               why=f"the compiled init holds it as a constant; {_SEPARATE}")
    target_entropy_scale: float = _fixed(1.0, "target entropy = -scale * action size",
                                         why=f"the compiled alpha loss holds it as a constant; {_SEPARATE}")
    bootstrap_terminal: bool = _f(
        False, "if true, bootstrap through terminations (the reference code's done=0)", static=True)
    # --- imitation algorithm ----------------------------------------------------------------
    algo: str = _f("tdil", "tdil (variants below) | bc | gail | pwil (baselines, tdil_jax/baselines/)",
                   static=True)
    # --- TDIL (docs/DESIGN.md §1-5, §7) ------------------------------------------------------------
    variant: str = _f("tdil+bc", "tdil+bc (beta=0, BC) | tdil+irl (beta=0.9, no BC) | tdil (no BC)",
                      static=True)
    demo: str = _f("", "demo file (.npz); empty: the demo shipped for `env`", static=True)
    num_demos: int = _f(1, "expert episodes used (1-3)", static=True)
    disc_hidden_sizes: tuple[int, ...] = _f((256, 256, 256), "transition/GAIL discriminator layers",
                                            static=True)
    disc_lr: float = _lr(3e-4, "transition discriminator learning rate (Adam)", ("tdil",))
    disc_tau: float = _hp(1e-4, "target discriminator Polyak rate (docs/DESIGN.md §2)", ("tdil",))
    alpha_pos: float = _hp(0.99, "alpha: weight of positives; easy negatives get 1 - alpha (docs/DESIGN.md §1)",
                           ("tdil",))
    hard_negatives: bool = _f(True, "use reversed pairs (s', s) as hard negatives", static=True)
    beta: float = _hp(-1.0, "R_agg = beta*R_IRL + (1-beta)*R_TDIL; -1 means the variant's default",
                      ("tdil",), value="effective_beta", switch=True)
    gail_lr: float = _lr(3e-4, "GAIL discriminator learning rate (Adam)", ("tdil", "gail"),
                         when=("has_gail", "there is no GAIL discriminator with beta = 0; set --beta > 0 "
                                           "or --variant tdil+irl"))
    bc_weight: float = _hp(-1.0, "BC loss weight; -1 means the variant's default (1 for tdil+bc, else 0)",
                           ("tdil",), value="effective_bc_weight", switch=True)
    actor_filter: float = _hp(10.0, "actor trains on agent states whose reward < filter x expert mean",
                              ("tdil",))
    expert_critic_step: bool = _f(True, "second critic step on the expert batch (docs/DESIGN.md §7)", static=True)
    # levers beyond the paper (issue 28; each off by default, so a run is the paper's)
    q_norm: float = _hp(0.0, "c > 0: the actor loss is scaled by c / mean|Q| (detached; TD3+BC's "
                        "lambda) so the BC step is not swamped by Q's scale; 0: off (the paper)", ("tdil",),
                        switch=True)
    relative_reward: float = _hp(0.0, "> 0 (e.g. 1): R_TDIL is divided by the expert batch's mean R_TDIL "
                                 "(detached), the paper's relative reward as SAC's reward, so Q is "
                                 "O(1/(1-gamma)); 0: the raw sum (the paper)", ("tdil",), switch=True)
    bc_in_actor: bool = _f(False, "true: the BC loss is added to the actor loss of step 4 (one Adam step, "
                           "TD3+BC's form) instead of its own step 7 (the paper and the authors' code)",
                           static=True)
    fixed_alpha: float = _hp(-1.0, "> 0: a fixed entropy temperature (the authors' README gives one "
                             "per task, hopper log alpha = -4.6); -1: learned (docs/DESIGN.md §6)", ("tdil",),
                             switch=True)
    q_start: float = _hp(0.0, "> 0: the Q term enters the actor loss only after this many gradient updates "
                         "(before, the actor steps on BC and the entropy term alone while D_hat and the "
                         "critic learn from the BC policy's data: a BC warm start); 0: from the first "
                         "update (the paper)", ("tdil",), switch=True)
    reward_path: str = _f("faithful", "faithful | split | split_bf16 (see tdil_jax.rewards)", static=True)
    relabel_every: int = _f(
        0, "0: every sampled batch is relabelled from D_hat (the reference). K > 0: amortised: "
        "R_TDIL is stored at insert time and the whole buffer and demo are relabelled from D_hat "
        "every K iterations; batches read the stored values", static=True)
    multistep_ks: tuple[int, ...] = _f(
        (), "multi-step expert proximity (docs/MULTISTEP.md): the k set of the k-step "
        "discriminators D^(k), e.g. 1,2,4 (strictly increasing, starting with 1); one network "
        "with a logit head per k. Empty: one-step TDIL", static=True)
    multistep_weights: tuple[float, ...] = _hp(
        (), "weights w_k of R_tot = sum_k w_k R^(k), one per k; empty: 1/(k |K|) (keeps "
        "R_TDIL's scale on the expert path). Dynamic: sweep with --sweep multistep_weights=1/0/0,...",
        ("tdil",), value="effective_multistep_weights",
        when=("multistep_ks", "needs multistep_ks (set e.g. --set multistep_ks=1,2,4)"))
    # --- PWIL baseline (Dadashi et al. 2021) -----------------------------------------------
    pwil_scale: float = _hp(5.0, "PWIL reward r = scale * exp(-sharpness * T * cost / sqrt(dim))",
                            ("pwil",))
    pwil_sharpness: float = _hp(5.0, "PWIL reward sharpness (beta in the PWIL paper)", ("pwil",))

    def __post_init__(self):
        _validate(self)

    # Derived values ------------------------------------------------------------------
    @property
    def updates_per_iteration(self) -> int:
        return int(round(self.updates_per_env_step * self.num_envs))

    @property
    def iterations_per_chunk(self) -> int:
        return self.chunk_env_steps // self.num_envs

    @property
    def num_chunks(self) -> int:
        train_steps = max(self.total_env_steps - self.warmup_steps, 0)
        return max(1, math.ceil(train_steps / self.chunk_env_steps))

    @property
    def warmup_iterations(self) -> int:
        return math.ceil(self.warmup_steps / self.num_envs)

    @property
    def method(self) -> str:
        """The name a run is known by: the TDIL variant, or the baseline's name."""
        return self.variant if self.algo == "tdil" else self.algo

    @property
    def effective_beta(self) -> float:
        if self.beta >= 0:
            return self.beta
        return 0.9 if self.variant == "tdil+irl" else 0.0

    @property
    def effective_multistep_weights(self) -> tuple[float, ...]:
        return self.multistep_weights or default_multistep_weights(self.multistep_ks)

    @property
    def has_gail(self) -> bool:
        """Whether the program trains a GAIL discriminator (--algo gail, or TDIL with beta > 0)."""
        return self.algo == "gail" or (self.algo == "tdil" and self.effective_beta > 0)

    @property
    def effective_bc_weight(self) -> float:
        if self.bc_weight >= 0:
            return self.bc_weight
        return 1.0 if self.variant == "tdil+bc" else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _validate(c: Config) -> None:
    def need(cond: bool, field: str, msg: str):
        if not cond:
            raise ConfigError(f"config field '{field}' = {getattr(c, field)!r}: {msg}")

    for name in ("total_env_steps", "num_envs", "chunk_env_steps", "eval_every", "eval_episodes",
                 "episode_length", "batch_size", "buffer_size", "checkpoint_every", "keep_checkpoints"):
        v = getattr(c, name)
        need(isinstance(v, int) and not isinstance(v, bool) and v > 0, name,
             "must be a positive integer")
    need(isinstance(c.preset, str) and c.preset != "", "preset", "must be a non-empty name")
    need(isinstance(c.warmup_steps, int) and c.warmup_steps >= 0, "warmup_steps", "must be >= 0")
    need(isinstance(c.eval_random_steps, int) and not isinstance(c.eval_random_steps, bool)
         and 0 <= c.eval_random_steps < c.episode_length, "eval_random_steps",
         f"must be an integer in [0, episode_length) = [0, {c.episode_length})")
    for f in dataclasses.fields(c):  # NaN / inf never make sense (and would crash the checks below)
        v = getattr(c, f.name)
        if isinstance(v, float) or f.type in (float, "float"):
            need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), f.name,
                 "must be a finite number")
    need(c.updates_per_env_step > 0, "updates_per_env_step", "must be > 0")
    g = c.updates_per_env_step * c.num_envs
    need(abs(g - round(g)) < 1e-9 and round(g) >= 1, "updates_per_env_step",
         f"updates_per_env_step x num_envs = {g:g} must be a whole number >= 1")
    need(c.chunk_env_steps % c.num_envs == 0, "chunk_env_steps",
         f"must be a multiple of num_envs ({c.num_envs})")
    need(c.eval_every % c.chunk_env_steps == 0, "eval_every",
         f"must be a multiple of chunk_env_steps ({c.chunk_env_steps})")
    need(c.batch_size <= c.buffer_size, "batch_size", "must not exceed buffer_size")
    need(c.warmup_steps >= c.batch_size, "warmup_steps",
         "must be at least batch_size so the first batch samples real data")
    need(0.0 <= c.gamma < 1.0, "gamma", "must lie in [0, 1)")
    for name in ("actor_lr", "critic_lr", "alpha_lr", "disc_lr", "gail_lr", "init_alpha"):
        need(getattr(c, name) > 0 and math.isfinite(getattr(c, name)), name, "must be a positive number")
    need(0.0 < c.tau <= 1.0, "tau", "must lie in (0, 1]")
    need(0.0 < c.disc_tau <= 1.0, "disc_tau", "must lie in (0, 1]")
    need(0.0 < c.alpha_pos < 1.0, "alpha_pos", "alpha must lie in (0, 1), e.g. 0.99")
    need(c.beta == -1.0 or 0.0 <= c.beta <= 1.0, "beta", "beta must lie in [0, 1] (or -1 for the variant default)")
    need(c.bc_weight == -1.0 or c.bc_weight >= 0.0, "bc_weight", "must be >= 0 (or -1 for the variant default)")
    need(c.algo in ALGOS, "algo", f"unknown algorithm; known: {', '.join(ALGOS)}")
    need(c.variant in VARIANTS, "variant", f"unknown variant; known: {', '.join(VARIANTS)}")
    need(isinstance(c.relabel_every, int) and not isinstance(c.relabel_every, bool) and c.relabel_every >= 0,
         "relabel_every", "must be an integer >= 0 (0 = relabel every batch)")
    need(c.pwil_scale > 0, "pwil_scale", "must be > 0")
    need(c.pwil_sharpness > 0, "pwil_sharpness", "must be > 0")
    need(1 <= c.num_demos <= 3, "num_demos", "must be 1, 2 or 3")
    need(c.actor_filter > 0, "actor_filter", "must be > 0")
    need(c.q_norm >= 0, "q_norm", "must be >= 0 (0 = off; TD3+BC uses 2.5)")
    need(c.relative_reward >= 0, "relative_reward", "must be >= 0 (0: the raw sum; > 0: relative)")
    need(c.fixed_alpha == -1.0 or c.fixed_alpha > 0, "fixed_alpha", "must be > 0 (or -1: learned)")
    need(c.q_start >= 0, "q_start", "must be >= 0 gradient updates (0 = off)")
    need(c.reward_path in REWARD_PATHS, "reward_path",
         "known: " + ", ".join(REWARD_PATHS))
    _validate_multistep(c, need)
    _validate_protocols(c, need)
    for name in ("hidden_sizes", "disc_hidden_sizes"):
        v = getattr(c, name)
        need(isinstance(v, tuple) and len(v) >= 1 and all(isinstance(h, int) and h > 0 for h in v),
             name, "must be a non-empty tuple of positive integers")
    from tdil_jax.envs import KNOWN_ENVS  # local import: envs imports nothing from here

    need(c.env in KNOWN_ENVS, "env", f"unknown environment; known: {', '.join(KNOWN_ENVS)}")


def _validate_protocols(c: Config, need) -> None:
    from tdil_jax import protocols
    from tdil_jax.envs import RESET_NOISE_ENVS

    ps = c.eval_protocols
    need(isinstance(ps, tuple) and all(isinstance(p, str) for p in ps), "eval_protocols",
         "must be a tuple of strings, e.g. random_start:20,reset_noise:0.05")
    try:
        parsed = protocols.parse_all(ps, c.episode_length)
    except protocols.ProtocolError as e:
        need(False, "eval_protocols", str(e))
    need(c.env in RESET_NOISE_ENVS or all(p.kind != "reset_noise" for p in parsed), "eval_protocols",
         f"{c.env} has no reset-noise scale: use random_start:K only (reset_noise runs on "
         f"{', '.join(RESET_NOISE_ENVS)})")


def default_multistep_weights(ks) -> tuple[float, ...]:
    """w_k = 1 / (k |K|): R^(k) on the expert path is about k (the next k expert states are
    reachable within k), so each weighted term is about 1/|K| there and R_tot keeps R_TDIL's
    scale; off the path the terms fall off with the steps to it (docs/MULTISTEP.md)."""
    return tuple(1.0 / (k * len(ks)) for k in ks)


def _validate_multistep(c: Config, need) -> None:
    ks, ws = c.multistep_ks, c.multistep_weights
    need(isinstance(ks, tuple) and all(isinstance(k, int) and not isinstance(k, bool) for k in ks),
         "multistep_ks", "must be a tuple of integers, e.g. 1,2,4")
    need(isinstance(ws, tuple) and all(isinstance(w, (int, float)) and not isinstance(w, bool) for w in ws),
         "multistep_weights", "must be a tuple of numbers, e.g. 0.5,0.25,0.25")
    if not ks:
        need(not ws, "multistep_weights", "needs multistep_ks (set e.g. --set multistep_ks=1,2,4)")
        return
    need(ks[0] == 1, "multistep_ks", "must start with 1 (the one-step discriminator), e.g. 1,2,4")
    need(all(a < b for a, b in zip(ks, ks[1:])), "multistep_ks", "must be strictly increasing, e.g. 1,2,4")
    need(ks[-1] <= c.episode_length, "multistep_ks",
         f"k = {ks[-1]} exceeds episode_length ({c.episode_length}): no pair spans more than an episode")
    need(ks[-1] * c.num_envs <= c.buffer_size, "multistep_ks",
         f"a {ks[-1]}-step chain of {c.num_envs} envs needs {ks[-1] * c.num_envs} buffer slots; raise "
         f"buffer_size ({c.buffer_size}) or lower the largest k")
    need(c.algo == "tdil", "multistep_ks", f"multi-step proximity is part of TDIL: use --algo tdil (not {c.algo})")
    if ws:
        need(len(ws) == len(ks), "multistep_weights", f"needs one weight per k ({len(ks)} for {ks})")
        need(all(math.isfinite(w) for w in ws), "multistep_weights", "must be finite numbers")
        need(all(w >= 0 for w in ws), "multistep_weights", "each weight must be >= 0")
        need(any(w > 0 for w in ws), "multistep_weights", "at least one weight must be > 0")


# Per-environment presets (fields that differ from the dataclass defaults).
# GPU-sized: many environments in parallel, several updates per iteration.
_GPU = dict(num_envs=128, updates_per_env_step=0.5, batch_size=512, chunk_env_steps=25_600,
            eval_every=51_200, warmup_steps=8192)
# Robust evaluation beside the nominal one (tdil_jax.protocols): 20 random first actions, and
# 10x the reset noise of hopper / walker2d (brax's scale 5e-3; 5x for humanoid's 1e-2, 5x for
# halfcheetah's and ant's 0.1)
_ROBUST = ("random_start:20", "reset_noise:0.05")
PRESETS: dict[str, dict[str, Any]] = {
    "hopper": dict(_GPU, total_env_steps=2_000_000, eval_protocols=_ROBUST),
    "walker2d": dict(_GPU, total_env_steps=3_000_000, eval_protocols=_ROBUST),
    "halfcheetah": dict(_GPU, total_env_steps=3_000_000, eval_protocols=("random_start:20", "reset_noise:0.5")),
    "ant": dict(_GPU, total_env_steps=3_000_000, eval_protocols=("random_start:20", "reset_noise:0.5")),
    "humanoid": dict(_GPU, total_env_steps=5_000_000, eval_protocols=_ROBUST),
    # AdroitHandDoor-v1 as the paper runs it: 200-step episodes, up to 1M steps, evaluation
    # episodes that start with five random-action steps (success rate beside the return);
    # robust: 20 random first steps (the door has no reset-noise scale)
    "door": dict(_GPU, total_env_steps=1_000_000, episode_length=200, eval_random_steps=5,
                 eval_protocols=("random_start:20",)),
    # cheap environments for tests and demos of the code path
    "point": dict(episode_length=50, total_env_steps=20_000, chunk_env_steps=1000, eval_every=5000,
                  warmup_steps=500, hidden_sizes=(64, 64), disc_hidden_sizes=(64, 64),
                  batch_size=64, buffer_size=50_000, eval_episodes=4, checkpoint_every=5000),
}


# Settings affordable on a CPU of a few cores (`--cpu`, issue #22), applied over the env's
# preset. Each differs from the reference (docs/DESIGN.md §1-7) for throughput only (reasons beside each
# field; the measured speed and learning curve: bench/results/hopper_cpu/).
CPU_PRESET: dict[str, Any] = dict(
    total_env_steps=200_000,
    num_envs=4,                      # ref. 1: four envs per iteration amortise the env-step overhead
    updates_per_env_step=1.0,        # as the reference
    batch_size=64,                   # ref. 256: SAC and D updates 4x cheaper
    hidden_sizes=(256, 256),         # ref. 3x256: the shipped demos' experts used 2x256; half the SAC cost
    disc_hidden_sizes=(128, 128),    # ref. 3x256: one 128x128 matmul per (s', s_e) pair, ~8x cheaper reward
    reward_path="split_bf16",        # bf16 hidden matmuls: 2x fp32 on an avx512_bf16 CPU, within 2 % of faithful;
                                     # the train CLI measures split against it and keeps the faster (cpu_note)
    relabel_every=2_500,             # amortised R_TDIL: stored at insert; buffer + demo relabelled every 10k env steps
    buffer_size=200_000,             # ref. 1e6: the run's length, so nothing is dropped either way
    warmup_steps=2000, chunk_env_steps=5000, eval_every=10_000, eval_episodes=5, checkpoint_every=20_000,
)


def field_types() -> dict[str, Any]:
    hints = typing.get_type_hints(Config)
    return {f.name: hints[f.name] for f in dataclasses.fields(Config)}


def coerce(name: str, value: Any) -> Any:
    """Converts a CLI/YAML value to the field's type, or raises ConfigError."""
    types = field_types()
    if name not in types:
        raise ConfigError(f"unknown config field '{name}'; known: {', '.join(sorted(types))}")
    t = types[name]
    try:
        if t is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "1", "yes", "false", "0", "no"):
                return value.lower() in ("true", "1", "yes")
            raise TypeError
        if t is int:
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            return int(float(value)) if isinstance(value, str) else int(value)
        if t is float:
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if t is str:
            if not isinstance(value, str):
                raise TypeError
            return value
        # tuple[int, ...] or tuple[float, ...]
        elem = (typing.get_args(t) or (int,))[0]
        if isinstance(value, str):
            value = [v for v in value.replace(",", " ").split()]
        if not isinstance(value, (list, tuple)) or any(isinstance(v, bool) for v in value):
            raise TypeError
        if elem is int and any(isinstance(v, float) and not v.is_integer() for v in value):
            raise TypeError
        return tuple(elem(v) for v in value)
    except (TypeError, ValueError, OverflowError):
        tname = getattr(t, "__name__", str(t))
        raise ConfigError(f"config field '{name}': {value!r} is not a valid {tname}") from None


def make_config(env: str = "hopper", overrides: Mapping[str, Any] | None = None, *, cpu: bool = False) -> Config:
    """The preset for `env` (with `CPU_PRESET` over it if `cpu`) and `overrides` applied
    (values coerced and validated)."""
    from tdil_jax.envs import KNOWN_ENVS

    if env not in KNOWN_ENVS:
        raise ConfigError(f"unknown environment {env!r}; known: {', '.join(KNOWN_ENVS)}")
    values: dict[str, Any] = {"env": env, **PRESETS.get(env, {}), **(CPU_PRESET if cpu else {})}
    for k, v in (overrides or {}).items():
        values[k] = coerce(k, v)
    return Config(**values)


# the repository's configs/ folder (beside the package in a clone or an editable install)
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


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


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Reads a YAML override file into a dict of coerced values (unknown keys refused)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {str(p)!r} is not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r} must hold a mapping of field: value")
    return {k: coerce(str(k), v) for k, v in data.items()}
