"""Configs of the benchmark protocol: the arms, the SAC hyperparameters, one run's
settings and how ``summarize`` scores runs.

The arms (method names), their display names and their order in the tables are owned
here, so the runner, the tables and the plots agree. A run saves its
:class:`RunConfig` as ``config.json`` in its run directory, and a rerun compares
against it before resuming (see :func:`RunConfig.identity`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from confounded_envs.config_fields import check_config
from confounded_envs.errors import UserError, is_int
from confounded_envs.registry import SHAPING_METHODS

__all__ = [
    "BASELINE",
    "DEVIATIONS",
    "ENGINES",
    "PRECISIONS",
    "deviations",
    "ARMS",
    "METHOD_ORDER",
    "DISPLAY",
    "INVARIANT_ARMS",
    "SB3_ONLY_ARMS",
    "ENGINE_OF_ARM",
    "shaping_of",
    "SHAPING_METHODS",
    "SACConfig",
    "RunConfig",
    "SummaryOptions",
    "check_arm",
    "order_methods",
    "parse_list",
    "parse_seeds",
]

BASELINE = "none"
# The arms, each with its display name, in the order the runner lists them: unshaped
# SAC on the masked env ("none"), the shaped variants (confounded_envs.SHAPING_METHODS,
# "constant" among them: phi = c, the alive-bonus control), "causal-invariant" (causal
# shaping policy-invariant under SAC's discount), SAC on the unmasked base env ("full",
# the confounding gap's reference) and the memory baseline. docs/benchmark.md, "Control
# arms", says what each control isolates.
DISPLAY = {
    BASELINE: "SAC Baseline",
    "causal": "Causal PBRS",
    "cql": "CQL PBRS",
    "trex": "T-REX PBRS",
    "constant": "Constant PBRS",
    "causal-invariant": "Causal PBRS (invariant)",
    "full": "Full State SAC",
    "framestack": "Frame-stack SAC",
    "recurrent": "Recurrent SAC",
}
ARMS = tuple(DISPLAY)
# The paper's column order, the controls just before causal, then anything else (e.g.
# your own algorithm) alphabetically.
METHOD_ORDER = (
    "full", "none", "cql", "trex", "recurrent", "framestack", "constant", "causal-invariant",
    "causal",
)  # fmt: skip
# Arms trained on another arm's potential with gamma_pbrs = SAC's gamma (so the shaping
# is policy-invariant under SAC's discount): arm -> the shaping its env loads.
INVARIANT_ARMS = {"causal-invariant": "causal"}
# The engines that train the protocol's SAC (benchmark/engines/); see docs/benchmark.md.
ENGINES = ("sb3", "batched", "recurrent")
# Arms the batched engine does not run (it stacks no frames): `--engine auto` gives them SB3.
SB3_ONLY_ARMS = ("framestack",)
# Arms with an engine of their own, chosen by the arm (`--engine` need not name it).
ENGINE_OF_ARM = {"recurrent": "recurrent"}
PRECISIONS = ("fp32", "bf16")
# Each engine's policy frequency when none is given: SB3 cannot delay the actor; the
# batched engine follows the paper's table (2, read as TD3's delay).
DEFAULT_POLICY_FREQUENCY = {"sb3": 1, "batched": 2, "recurrent": 2}
# Where our SAC differs from the paper's; each run saves its engine's in config.json.
_SHARED_DEVIATIONS = {
    "learning_starts_buffer_size": "not in the paper; CleanRL SAC defaults (5000, 1e6)",
}
_BATCHED_DEVIATIONS = {
    "snapshot_truncation": "a snapshot ends the running training episodes as a "
    "truncation would (the env resets, reseeded from (seed, step)); this makes a "
    "resumed run bit-identical to an uninterrupted one",
    "policy_delay": "--policy-frequency k: one actor update every k-th gradient step "
    "(TD3's reading; CleanRL makes k actor updates every k-th step)",
}
ENGINE_DEVIATIONS = {
    "sb3": {
        "recurrent_sac": "not in SB3; method 'recurrent' runs on its own engine "
        "(docs/benchmark.md, Recurrent SAC)",
        "policy_delay": "paper: actor trained every 2nd step; SB3 SAC: at every gradient step",
        "learning_rates": "SB3 has one lr; SplitLRSAC gives the critic optimizer its own (q_lr)",
        **_SHARED_DEVIATIONS,
    },
    "batched": {**_BATCHED_DEVIATIONS, **_SHARED_DEVIATIONS},
    # The paper gives only batch 16 and step size 50; docs/benchmark.md, "Recurrent SAC".
    "recurrent": {
        **_BATCHED_DEVIATIONS,
        **_SHARED_DEVIATIONS,
        "recurrent_design": "the paper gives no architecture: separate GRU encoders (128 "
        "units) for actor and critic over (obs, previous action, previous reward), as "
        "Ni et al. 2022; the twin Q heads share the critic's encoder",
        "segment_start_state": "a sampled segment's encoder state starts at zero at its "
        "first step (mid-episode too), not from the episode's history (no burn-in)",
    },
}
DEVIATIONS = ENGINE_DEVIATIONS["sb3"]  # what SB3 runs record
RESIDUAL_DEVIATION = (
    "paper: 'Num Residual Blocks 2' for the online nets; default here: the plain MLP of "
    "--net-arch (see --residual-blocks)"
)


def deviations(engine: str, residual_blocks: int) -> dict[str, str]:
    """The deviations a run of ``engine`` records in its config.json."""
    devs = dict(ENGINE_DEVIATIONS[engine])
    if residual_blocks != 2:
        devs["residual_blocks"] = RESIDUAL_DEVIATION
    return devs


# Training seeds stay below this; evaluation seeds are drawn at or above it.
MAX_TRAIN_SEED = 1 << 31


def check_arm(method: str) -> str:
    """``method`` if it is one of :data:`ARMS`.

    Raises:
        UserError: naming the arms to choose from.
    """
    if method not in ARMS:
        parts = set(re.split(r"[-+_,]", method))
        if "recurrent" in parts and parts & set(SHAPING_METHODS):
            raise UserError(
                f"method {method!r}: recurrent SAC with a shaping is out of scope (the "
                "'recurrent' arm trains unshaped); run 'recurrent' beside the shaped arm"
            )
        raise UserError(f"unknown method {method!r}; choose from {', '.join(ARMS)}")
    return method


def shaping_of(method: str) -> str | None:
    """The ``shaping=`` of arm ``method``'s training env (None: it trains unshaped)."""
    if method in INVARIANT_ARMS:
        return INVARIANT_ARMS[method]
    return method if method in SHAPING_METHODS else None


def order_methods(methods: Iterable[str]) -> list[str]:
    """The table order: :data:`METHOD_ORDER` first, then the rest alphabetically."""
    present = set(methods)
    known = [m for m in METHOD_ORDER if m in present]
    return known + sorted(present - set(METHOD_ORDER))


def _width(w: Any) -> bool:
    return is_int(w) and w > 0


@dataclass
class SACConfig:
    """SB3 SAC settings; the defaults are the paper's "Online Hyper Parameters" table.

    The paper's policy training frequency of 2 (delayed actor updates) has no SB3
    counterpart: SB3 SAC updates the actor at every gradient step. The paper gives
    no replay size or warm-up; ``buffer_size`` and ``learning_starts`` are the
    CleanRL SAC defaults, whose learning rates and update intervals the table matches.
    Each field's doc is its ``benchmark run`` flag's help; ``RANGES`` is checked when a
    config is made (:mod:`confounded_envs.config_fields`).
    """

    policy_lr: float = 3e-4
    """actor learning rate"""
    q_lr: float = 1e-3
    """critic learning rate (SB3 has one; ``SplitLRSAC`` gives the critic optimizer its own)"""
    batch_size: int = 512
    """minibatch size"""
    ent_coef: float = 0.2
    """entropy coefficient alpha, fixed (not tuned)"""
    gamma: float = 0.99
    """SAC's discount"""
    tau: float = 0.005
    """Polyak rate of the target critics"""
    train_freq: int = 1
    """environment steps between updates"""
    gradient_steps: int = 1
    """gradient steps per update"""
    target_update_interval: int = 1
    """gradient steps between target updates"""
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    """hidden layer widths of actor and critic"""
    buffer_size: int = 1_000_000
    """replay buffer size"""
    learning_starts: int = 5_000
    """random warm-up steps before training (must be below the run's total steps)"""
    device: str = "auto"
    """torch device ('auto', 'cpu', 'cuda', 'cuda:1')"""
    policy_frequency: int | None = None
    """one actor update every k-th gradient step (default: the engine's,
    ``DEFAULT_POLICY_FREQUENCY``: 2 on batched, the paper's; sb3 supports only 1)"""
    residual_blocks: int = 0
    """batched: K residual blocks of ``net_arch``'s one width instead of the plain MLP
    (the paper's table lists 2; engines/batched/nets.py says what a block is)"""
    seq_len: int = 50
    """recurrent: transitions a sampled segment, 1 to the episode limit (the paper's
    "Recurrent SAC Step Size")"""
    seq_batch: int = 16
    """recurrent: segments a gradient step (the paper's "Recurrent SAC Batch Size")"""

    RANGES: ClassVar[dict[str, str]] = {
        **dict.fromkeys(["policy_lr", "q_lr"], "positive"),
        "ent_coef": "nonnegative",
        **dict.fromkeys(["gamma", "tau"], "rate"),  # 0 < gamma, tau <= 1
        **dict.fromkeys(
            ["batch_size", "train_freq", "gradient_steps", "target_update_interval"],
            "positive_int",
        ),
        "buffer_size": "positive_int",
        "learning_starts": "nonnegative_int",
        "policy_frequency": "positive_int",
        "residual_blocks": "nonnegative_int",
        **dict.fromkeys(["seq_len", "seq_batch"], "positive_int"),
    }
    """the range of each numeric field (:mod:`confounded_envs.config_fields`)"""

    def __post_init__(self) -> None:
        check_config(self)
        widths = self.net_arch
        if not (isinstance(widths, (list, tuple)) and widths and all(_width(w) for w in widths)):
            raise UserError(
                f"bad SACConfig: net_arch must be a non-empty list of layer widths > 0 "
                f"(e.g. [256, 256]), got {widths!r}"
            )
        if not (isinstance(self.device, str) and self.device):
            raise UserError(
                f"bad SACConfig: device must be a torch device name such as 'auto', 'cpu' "
                f"or 'cuda', got {self.device!r}"
            )
        if self.residual_blocks and len(set(widths)) != 1:
            raise UserError(
                f"--residual-blocks needs one hidden width (e.g. --net-arch 256), got "
                f"{','.join(map(str, widths))}"
            )


@dataclass
class RunConfig:
    """One (env, method, seed) job of the protocol.

    Each field's doc is its ``benchmark run`` flag's help (where it has one); ``RANGES``
    is checked when a config is made (:mod:`confounded_envs.config_fields`).
    """

    env_id: str
    """the confounded env ID (for method 'full' its unmasked base task is trained)"""
    method: str
    """the arm, one of ``ARMS``"""
    seed: int
    """training seed, in [0, 2**31) (SB3 seeds torch, numpy and the env with it)"""
    total_steps: int = 1_000_000
    """env steps per run"""
    eval_every: int = 5_000
    """evaluate every this many steps (and at the last step)"""
    eval_episodes: int = 10
    """deterministic episodes per evaluation"""
    snapshot_every: int = 50_000
    """save model + replay buffer every this many steps (and at the end)"""
    frame_stack: int = 4
    """k, the observations stacked by the framestack baseline"""
    beta: float | None = None
    """PBRS scale (default: the paper's per task)"""
    gamma_pbrs: float = 1.0
    """PBRS discount of the potential; an arm of ``INVARIANT_ARMS`` (causal-invariant)
    gets SAC's gamma instead, and any other value is refused"""
    max_episode_steps: int | None = None
    """shorter episodes, for tests and quick checks (default: the env's limit)"""
    checkpoint_dir: str | None = None
    """potentials as DIR/<env_id>/<method>.safetensors (default: the registries)"""
    registry: str | None = None
    """a user checkpoint registry file (where the potentials are found)"""
    out: str = "runs/bench"
    """root of the results tree"""
    sac: SACConfig = field(default_factory=SACConfig)
    """the SAC hyperparameters"""
    engine: str = "sb3"
    """who trains SAC: sb3 (a process a seed), batched (the seeds of an env stacked
    in one process) or recurrent (method recurrent only, its seeds stacked). This is a
    config's own default; ``benchmark run`` resolves its ``--engine auto`` default per
    arm (batched; sb3 for framestack; recurrent for recurrent)"""
    precision: str = "fp32"
    """batched: bf16 matmuls with fp32 master weights (fp32 where the CPU lacks bf16;
    what was applied is recorded in config.json)"""
    keep_buffers: bool = False
    """keep a finished run's replay buffer (deleted by default; extending a run needs it)"""
    tensorboard_log: str | None = None
    """also log to TensorBoard: one run per run folder under this directory (eval and
    training returns, the shaping term, SAC's losses; needs the tensorboard package;
    default: CSV only)"""

    RANGES: ClassVar[dict[str, str]] = {
        **dict.fromkeys(
            ["total_steps", "eval_every", "eval_episodes", "snapshot_every", "frame_stack"],
            "positive_int",
        ),
        "max_episode_steps": "positive_int",
        "beta": "finite",
        "gamma_pbrs": "unit",
    }
    """the range of each numeric field but ``seed`` (:mod:`confounded_envs.config_fields`)"""

    # Fields a rerun may change without invalidating the saved run: a larger budget
    # continues it, snapshot cadence and paths only say where/how often to save. The
    # batched engine's snapshots end episodes, so there its cadence is part of the run.
    _MUTABLE = (
        "total_steps", "snapshot_every", "out", "checkpoint_dir", "registry", "tensorboard_log"
    )  # fmt: skip

    def __post_init__(self) -> None:
        if isinstance(self.sac, dict):
            self.sac = SACConfig(**self.sac)
        check_arm(self.method)
        self._check_engine()
        self._invariant_gamma()
        if not 0 <= self.seed < MAX_TRAIN_SEED:
            raise UserError(f"bad RunConfig: seed must be in [0, 2**31), got {self.seed!r}")
        check_config(self)

    def _check_engine(self) -> None:
        if self.engine not in ENGINES:
            raise UserError(f"unknown engine {self.engine!r}; choose from {', '.join(ENGINES)}")
        own = ENGINE_OF_ARM.get(self.method)
        if own is not None and self.engine != own:
            raise UserError(
                f"method {self.method!r} runs on its own engine ({own!r}); drop --engine "
                f"{self.engine} (or give --engine auto)"
            )
        if own is None and self.engine in ENGINE_OF_ARM.values():
            raise UserError(
                f"engine {self.engine!r} trains only method 'recurrent', not {self.method!r}; "
                "use --engine auto"
            )
        if self.engine == "recurrent" and self.precision != "fp32":
            raise UserError(f"--precision {self.precision}: the recurrent engine runs fp32 only")
        if self.precision not in PRECISIONS:
            raise UserError(f"unknown precision {self.precision!r}; choose from fp32, bf16")
        if self.sac.policy_frequency is None:
            self.sac.policy_frequency = DEFAULT_POLICY_FREQUENCY[self.engine]
        if self.engine == "sb3":
            for what, value, ok in (
                ("--policy-frequency", self.sac.policy_frequency, 1),
                ("--residual-blocks", self.sac.residual_blocks, 0),
                ("--precision", self.precision, "fp32"),
            ):
                if value != ok:
                    raise UserError(
                        f"{what} {value} needs --engine batched (SB3 SAC has no such setting)"
                    )
        elif self.method in SB3_ONLY_ARMS:
            raise UserError(
                "method 'framestack' runs on --engine sb3 only (the batched engine stacks "
                "no frames); run it in its own command with --engine sb3"
            )

    def _invariant_gamma(self) -> None:
        """An invariant arm's gamma_pbrs is SAC's gamma, by definition of the arm."""
        if self.method not in INVARIANT_ARMS:
            return
        # 1.0 is the field's default, i.e. not set: a CLI --gamma-pbrs is refused earlier.
        if self.gamma_pbrs not in (1.0, self.sac.gamma):
            raise UserError(
                f"method {self.method!r} sets gamma_pbrs to SAC's gamma ({self.sac.gamma}); "
                f"drop gamma_pbrs={self.gamma_pbrs} (or train 'causal' with it)"
            )
        self.gamma_pbrs = self.sac.gamma

    @property
    def mutable_fields(self) -> tuple[str, ...]:
        if self.engine != "sb3":
            return tuple(f for f in self._MUTABLE if f != "snapshot_every") + ("keep_buffers",)
        return (*self._MUTABLE, "keep_buffers")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the saved one."""
        return {k: v for k, v in self.to_dict().items() if k not in self.mutable_fields}

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> None:
        """Deprecated: ``config.json`` has one writer, ``ResultWriter.save_config`` (which
        the runner calls with the applied settings and versions too)."""
        import warnings

        from confounded_envs.atomic import write_json_atomic

        warnings.warn(
            "RunConfig.save is deprecated; config.json is written by "
            "ResultWriter.save_config (RunConfig.to_dict() gives the settings)",
            DeprecationWarning,
            stacklevel=2,
        )
        write_json_atomic(Path(path), {**self.to_dict(), **(extra or {})})


def parse_list(values: str | list[str] | None) -> list[str]:
    """``"a,b"`` or ``["a,b", "c"]`` (repeated flags) -> ``["a", "b", "c"]``."""
    if values is None:
        return []
    items = [values] if isinstance(values, str) else values
    return [v.strip() for item in items for v in item.split(",") if v.strip()]


def parse_seeds(value: str | int) -> list[int]:
    """``5`` -> seeds 0..4; ``"0,3,7"`` -> those seeds.

    Raises:
        UserError: not a positive count or a comma list of seeds in [0, 2**31).
    """
    text = str(value).strip()
    hint = "give a positive count (5: seeds 0-4) or a comma list of seeds (0,3,7)"
    try:
        seeds = [int(s) for s in parse_list(text)] if "," in text else list(range(int(text)))
    except ValueError:
        raise UserError(f"{value!r}: {hint}") from None
    if not seeds or any(not 0 <= s < MAX_TRAIN_SEED for s in seeds):
        raise UserError(f"{value!r}: {hint}, each in [0, 2**31)")
    return seeds


@dataclass
class SummaryOptions:
    """How ``summarize`` scores runs."""

    window: int = 10
    baseline: str = BASELINE
    ci: bool = True
    reps: int = 2000
    confidence: float = 0.95
    seed: int = 0
    ref_scores: dict[str, tuple[float, float]] = field(default_factory=dict)
    # Where ref_scores came from (the D4RL section's caption), and why an env has none.
    ref_source: str = ""
    ref_missing: dict[str, str] = field(default_factory=dict)
    # Only evaluations at or before this step count: the tables of a given budget,
    # reproducible from runs that have since gone further.
    max_steps: int | None = None
    # Also score the runs as they were at each of these steps: how a comparison moves
    # with the training budget (the "Budget trend" tables, budgets.csv).
    budgets: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.window <= 0 or self.reps <= 0:
            raise UserError(f"window and reps must be positive, got {self.window}, {self.reps}")
        if not 0 < self.confidence < 1:
            raise UserError(f"confidence must be in (0, 1), got {self.confidence}")
