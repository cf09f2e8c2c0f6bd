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
from typing import Any

from confounded_envs.errors import UserError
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
DEVIATIONS = ENGINE_DEVIATIONS["sb3"]  # what SB3 runs record (the default engine)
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


@dataclass
class SACConfig:
    """SB3 SAC settings; the defaults are the paper's "Online Hyper Parameters" table.

    The paper's policy training frequency of 2 (delayed actor updates) has no SB3
    counterpart: SB3 SAC updates the actor at every gradient step. The paper gives
    no replay size or warm-up; ``buffer_size`` and ``learning_starts`` are the
    CleanRL SAC defaults, whose learning rates and update intervals the table matches.
    """

    policy_lr: float = 3e-4
    q_lr: float = 1e-3
    batch_size: int = 512
    ent_coef: float = 0.2  # fixed alpha, not tuned
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1
    target_update_interval: int = 1
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    buffer_size: int = 1_000_000
    learning_starts: int = 5_000
    device: str = "auto"
    # One actor update every k-th gradient step; None: the engine's default
    # (DEFAULT_POLICY_FREQUENCY). SB3 supports only 1.
    policy_frequency: int | None = None
    # 0: the plain MLP of net_arch; K > 0: K residual blocks of net_arch's single width
    # (batched engine only; engines/batched/nets.py says what a block is).
    residual_blocks: int = 0
    # Recurrent engine: a gradient step samples seq_batch segments of seq_len transitions
    # a seed (the paper's "Recurrent SAC Batch Size 16" and "Step Size 50").
    seq_len: int = 50
    seq_batch: int = 16

    def __post_init__(self) -> None:
        for name in ("seq_len", "seq_batch"):
            if getattr(self, name) < 1:
                flag = "--" + name.replace("_", "-")
                raise UserError(f"{flag} must be at least 1, got {getattr(self, name)}")
        if self.policy_frequency is not None and self.policy_frequency < 1:
            raise UserError(f"policy_frequency must be >= 1, got {self.policy_frequency}")
        if self.residual_blocks < 0:
            raise UserError(f"residual_blocks must be >= 0, got {self.residual_blocks}")
        if self.residual_blocks and len(set(self.net_arch)) != 1:
            raise UserError(
                f"--residual-blocks needs one hidden width (e.g. --net-arch 256), got "
                f"{','.join(map(str, self.net_arch))}"
            )


@dataclass
class RunConfig:
    """One (env, method, seed) job of the protocol.

    Attributes:
        env_id: the confounded env ID (for ``method="full"`` its unmasked base task is trained).
        method: one of :data:`ARMS`.
        seed: training seed (SB3 seeds torch, numpy and the env with it).
        total_steps: environment steps to train for.
        eval_every: evaluate every this many steps (and at ``total_steps``).
        eval_episodes: deterministic episodes per evaluation.
        snapshot_every: save model + replay buffer every this many steps (and at the end).
        frame_stack: observations stacked by the ``framestack`` baseline.
        beta, gamma_pbrs: PBRS scale (``None``: the paper's value) and discount; an arm
            of :data:`INVARIANT_ARMS` gets ``sac.gamma`` (any other value but the
            default 1.0 is refused).
        max_episode_steps: override the env's episode limit (tests, quick checks).
        checkpoint_dir, registry: where the shaping potentials are found.
        out: root of the results tree.
        engine: ``"sb3"`` (one process a seed), ``"batched"`` (seeds stacked in one
            process) or ``"recurrent"`` (method ``recurrent`` only: its seeds stacked).
        precision: ``"fp32"`` or ``"bf16"`` matmuls (batched engine; falls back to fp32
            on a CPU without native bf16, recorded in config.json).
        keep_buffers: keep a finished run's replay buffer (deleted by default).
        tensorboard_log: also log to TensorBoard, one run per run folder under this
            directory (``None``: CSV only).
    """

    env_id: str
    method: str
    seed: int
    total_steps: int = 1_000_000
    eval_every: int = 5_000
    eval_episodes: int = 10
    snapshot_every: int = 50_000
    frame_stack: int = 4
    beta: float | None = None
    gamma_pbrs: float = 1.0
    max_episode_steps: int | None = None
    checkpoint_dir: str | None = None
    registry: str | None = None
    out: str = "runs/bench"
    sac: SACConfig = field(default_factory=SACConfig)
    engine: str = "sb3"
    precision: str = "fp32"
    keep_buffers: bool = False
    tensorboard_log: str | None = None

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
            raise UserError(f"seed must be in [0, 2**31), got {self.seed}")
        for name in ("total_steps", "eval_every", "eval_episodes", "snapshot_every"):
            if getattr(self, name) <= 0:
                raise UserError(f"{name} must be positive, got {getattr(self, name)}")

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
