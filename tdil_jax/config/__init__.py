"""Run configuration: one frozen, validated dataclass shared by the CLIs and notebooks.

Presets per environment live in code (tdil_jax/config/presets.py: the fast default); YAML files only
override fields. Named configs are the repository's `configs/NAME.yaml`
(`--config reference`: the authors' setting); `Config.preset` records which one a run used.
Every field is documented where it is declared. Fields marked ``static`` fix shapes or loop
lengths (they change the compiled program). Every other field is declared, once, with how a
run reads it, which is also how one program varies it per run (tdil_jax/config/hparams.py derives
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

from tdil_jax.config import algorithms
from tdil_jax.config.algorithms import LEARNERS
from tdil_jax.config.presets import CPU_PRESET, CPU_TDIL_BC, PRESETS
from tdil_jax.config.named import CONFIG_DIR, named_configs, resolve_config  # noqa: F401  (re-exported)
from tdil_jax.config.validation import REWARD_PATHS, ConfigError, default_multistep_weights, validate  # noqa: F401

# LEARNERS (tdil_jax/config/algorithms.py): the coefficient sets a field's `reads` may name
_SAC = ("sac", "tdil", "gail", "pwil")   # the learners that train SAC's critic and temperature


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
        (), "perturbed evaluations run beside the nominal one at every eval (tdil_jax.envs.protocols): "
        "random_start:K (K uniform random first actions) and reset_noise:S (reset noise scale S), "
        "e.g. random_start:20,reset_noise:0.05; the MuJoCo presets set two. Selection stays nominal",
        static=True)
    episode_length: int = _f(1000, "steps before an episode is truncated", static=True)
    warmup_steps: int = _f(2000, "environment steps from the untrained stochastic policy before updates",
                           static=True)
    warmup_actions: str = _f("policy", "the warm-up's actions: policy (the untrained stochastic policy's, as "
                             "brax's SAC) | uniform (uniform in [-1, 1], as the C-physics hopper expert's SAC)",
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
    train_terminate: bool = _f(
        True, "false: the training envs of ant / humanoid run on when the body is unhealthy (brax then "
        "pays the healthy reward only while healthy), a shaping for SAC experts; evaluation, selection "
        "and demos always use the task's terminating env", static=True)
    unhealthy_termination: str = _f(
        "task", "task: the registry's form (hopper / walker2d run on when unhealthy, ant / humanoid end); "
        "train: training episodes end when the body is unhealthy, evaluation keeps the task's form; "
        "train+eval: both end there (the Gym tasks' form)", static=True)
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
    q_norm: float = _hp(0.0, "c > 0: the actor loss scaled by c / mean|Q| (detached; TD3+BC's lambda) so BC "
                        "is not swamped by Q's scale; 0: off (the paper)", ("tdil",), switch=True)
    q_norm_scope: str = _f("loss", "what q_norm scales: loss (all of alpha log pi - Q, TD3+BC's form) | q (the "
                           "Q term only: alpha keeps its units when Q grows with it)", static=True)
    relative_reward: float = _hp(0.0, "> 0 (e.g. 1): R_TDIL is divided by the expert batch's mean R_TDIL "
                                 "(detached), the paper's relative reward as SAC's reward, so Q is "
                                 "O(1/(1-gamma)); 0: the raw sum (the paper)", ("tdil",), switch=True)
    bc_in_actor: bool = _f(False, "true: the BC loss is added to the actor loss of step 4 (one Adam step, "
                           "TD3+BC's form) instead of its own step 7 (the paper and the authors' code)",
                           static=True)
    fixed_alpha: float = _hp(-1.0, "> 0: a fixed entropy temperature (the authors' README gives one "
                             "per task, hopper log alpha = -4.6); -1: learned (docs/DESIGN.md §6)", ("tdil",),
                             switch=True)
    q_start: float = _hp(0.0, "> 0: SAC's actor loss (alpha log pi - Q) enters only after this many gradient "
                         "updates; before, the actor learns from BC alone and alpha stays at its value while "
                         "D_hat and the critic learn from the BC policy's data (a BC warm start, "
                         "tdil_jax/agent/levers.py); 0: from the first update (the paper)", ("tdil",), switch=True)
    q_start_entropy: float = _hp(0.0, "w > 0 (with q_start): while gated, the actor's loss adds "
                                 "w (H - H_target)^2, holding its entropy at SAC's target so the BC policy's "
                                 "data cover actions at SAC's scale; 0: the entropy is free while gated",
                                 ("tdil",), when=("q_start", "no gate to hold it in; set q_start > 0"), switch=True)
    bc_own_optimizer: bool = _f(False, "true: step 7's BC step has an Adam state of its own (learning rate "
                                "bc_lr) instead of sharing the actor's with step 4 (the paper's code)", static=True)
    bc_lr: float = _lr(3e-4, "learning rate of BC's own Adam (bc_own_optimizer)", ("tdil",),
                       when=("bc_own_optimizer", "BC shares the actor's optimiser; set bc_own_optimizer=true"))
    actor_out_scale: float = _f(1.0, "the actor's output layer's initial kernel is Flax's default times this "
                                "(e.g. 0.01, small as in PyTorch-style inits, so the initial mean actions sit "
                                "near 0, where tanh is not saturated); 1: Flax's default", static=True)
    critic_layer_norm: bool = _f(False, "true: a LayerNorm between each hidden Dense and its ReLU in both "
                                 "critics, which keeps Q from growing without bound off the data (as in "
                                 "Ball et al. 2023, RLPD); false: plain MLPs (the paper)", static=True)
    critic_entropy: bool = _f(True, "true: the critics' soft target r + gamma (Q' - alpha log pi') (SAC, the "
                              "paper); false: r + gamma Q', the entropy term in the actor's loss only (Yu et al. "
                              "2022, 'Do you need the entropy reward (in practice)?')", static=True)
    actor_states: str = _f("agent", "the states step 4's SAC actor loss (alpha log pi - Q) is taken on: agent "
                           "(the replay batch's, the paper) | expert (the demo batch's, where the critic has "
                           "seen the demonstrator's actions; the actor filter does not apply)", static=True)
    reward_path: str = _f("faithful", "faithful | split | split_bf16 (see tdil_jax.agent.rewards)", static=True)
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
        validate(self)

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
    def total_updates(self) -> int:
        """Gradient updates of the whole run (warm-up excluded)."""
        return max(self.total_env_steps - self.warmup_steps, 0) * self.updates_per_iteration // self.num_envs

    @property
    def warmup_iterations(self) -> int:
        return math.ceil(self.warmup_steps / self.num_envs)

    @property
    def method(self) -> str:
        """The name a run is known by: its algorithm's variant (TDIL's), or the algorithm's name."""
        return algorithms.get(self.algo).method(self)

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
        """Whether the program trains a GAIL discriminator (its algorithm says: --algo gail, or
        TDIL with beta > 0)."""
        return algorithms.get(self.algo).trains_gail(self)

    @property
    def effective_bc_weight(self) -> float:
        if self.bc_weight >= 0:
            return self.bc_weight
        return 1.0 if self.variant == "tdil+bc" else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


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


def make_config(env: str = "hopper", overrides: Mapping[str, Any] | None = None, *, cpu: bool = False,
                tdil_levers: bool | None = None) -> Config:
    """The preset for `env` (with `CPU_PRESET` over it if `cpu`) and `overrides` applied
    (values coerced and validated). With `tdil_levers` (default: `cpu`) a TDIL+BC run also takes
    `CPU_TDIL_BC` for the fields `overrides` leaves unset; the CLI turns it off under --config."""
    from tdil_jax.envs import KNOWN_ENVS

    if env not in KNOWN_ENVS:
        raise ConfigError(f"unknown environment {env!r}; known: {', '.join(KNOWN_ENVS)}")
    values: dict[str, Any] = {"env": env, **PRESETS.get(env, {}), **(CPU_PRESET if cpu else {})}
    overrides = overrides or {}
    for k, v in overrides.items():
        values[k] = coerce(k, v)
    default = Config.__dataclass_fields__
    tdil_bc = (values.get("algo", default["algo"].default) == "tdil"
               and values.get("variant", default["variant"].default) == "tdil+bc")
    if (cpu if tdil_levers is None else tdil_levers) and tdil_bc:
        values.update({k: coerce(k, v) for k, v in CPU_TDIL_BC.items() if k not in overrides})
    return Config(**values)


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
