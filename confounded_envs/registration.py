"""Registration of the confounded env IDs, and the factories ``gym.make`` calls.

Every ID is ``Confounded<base>-mask<dims>`` with one string entry point plus
kwargs (never a lambda), so ``gym.make`` works in a fresh process, from a
stored ``EnvSpec`` and in ``AsyncVectorEnv`` workers.

Example:
    >>> import gymnasium as gym, confounded_envs
    >>> env = gym.make("ConfoundedHopper-v5-mask2")
    >>> env.observation_space.shape
    (10,)
    >>> confounded_envs.register_confounded("Walker2d-v5", mask=[3])
    'ConfoundedWalker2d-v5-mask3'
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from confounded_envs.checkpoints import Checkpoint, load_checkpoint
from confounded_envs.errors import UserError, is_int
from confounded_envs.ids import confounded_id
from confounded_envs.masks import validate_mask
from confounded_envs.potential import ConstantPotential, MLPPotential, Potential, as_potential
from confounded_envs.registry import (
    CONSTANT,
    CONSTANT_SOURCE,
    FITTED_METHODS,
    SHAPING_METHODS,
    CheckpointNotFoundError,
    TaskEntry,
    find_checkpoint,
    fit_command,
    package_registry,
)
from confounded_envs.wrappers import MaskObservation, PotentialShapedReward, TrueReturnInfo
from confounded_envs.wrappers.adroit_reward import fix_adroit_reward
from confounded_envs.wrappers.mask_observation import box_1d
from confounded_envs.wrappers.shaping import check_pbrs_args
from confounded_envs.wrappers.vector import VectorPotentialShapedReward, VectorTrueReturnInfo

__all__ = [
    "make_confounded",
    "make_confounded_vector",
    "register_confounded",
    "register_all",
    "resolve_shaping",
    "registered_ids",
]

ENTRY_POINT = "confounded_envs.registration:make_confounded"
VECTOR_ENTRY_POINT = "confounded_envs.registration:make_confounded_vector"
Shaping = str | Path | Callable[[np.ndarray], float] | Potential | None


def _import_requires(base_id: str, requires: str | None) -> None:
    """Import (and so register) the package a base task needs, or say how to install it."""
    if requires:
        try:
            gym.register_envs(importlib.import_module(requires))
        except ImportError as e:
            raise ImportError(
                f"{base_id} needs the package {requires!r}: pip install 'confounded-envs[adroit]'"
            ) from e


def _base_creator(base_id: str, requires: str | None) -> tuple[Callable[..., gym.Env], dict]:
    _import_requires(base_id, requires)
    spec = gym.spec(base_id)
    entry_point = spec.entry_point
    if entry_point is None:
        raise UserError(f"{base_id} is registered without an entry point; it cannot be built.")
    creator = load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    return cast(Callable[..., gym.Env], creator), dict(spec.kwargs)


def _task(base_id: str) -> TaskEntry | None:
    return package_registry().task(base_id)


def resolve_shaping(
    shaping: Shaping,
    env_id: str,
    base_id: str,
    obs_dim: int,
    registry: str | Path | None = None,
    checkpoint_dir: str | Path | None = None,
    constant: float | None = None,
) -> tuple[Potential | None, str | None]:
    """Turn ``shaping=`` into a potential and the method name it stands for.

    ``constant`` overrides the ``c`` of ``shaping="constant"`` (default: the causal
    checkpoint's ``phi_mean``); it is refused with any other shaping.

    Raises:
        UserError: unknown method name, or no checkpoint for (env, method); the
            message names the ``potentials.fit`` command that would make one.
    """
    if constant is not None and shaping != CONSTANT:
        raise UserError(
            f"constant={constant!r} is the value of shaping='constant', but shaping is "
            f"{shaping!r}; pass shaping='constant' or drop constant=."
        )
    if shaping is None or (isinstance(shaping, str) and shaping.lower() == "none"):
        return None, None
    if isinstance(shaping, Checkpoint):
        return MLPPotential(shaping), shaping.metadata.method
    if not isinstance(shaping, (str, Path)):
        if not callable(shaping):
            raise UserError(
                f"shaping must be None, a method name, a path or a callable, got {shaping!r}"
            )
        return as_potential(shaping), None
    if shaping == CONSTANT:
        where = (base_id, obs_dim, registry, checkpoint_dir)
        return _constant_potential(env_id, *where, constant), CONSTANT
    if isinstance(shaping, str) and shaping in FITTED_METHODS:
        ckpt = _registered(env_id, shaping, base_id, obs_dim, registry, checkpoint_dir)
        return MLPPotential(ckpt), shaping
    path = Path(shaping)
    if path.suffix in (".safetensors", ".json") or path.exists():
        ckpt = load_checkpoint(path, obs_dim=obs_dim, env_id=env_id)
        return MLPPotential(ckpt), ckpt.metadata.method
    raise UserError(
        f"unknown shaping {shaping!r}: use None, one of {list(SHAPING_METHODS)}, a path to a "
        ".safetensors checkpoint, or a callable obs -> float."
    )


def _registered(
    env_id: str,
    method: str,
    base_id: str,
    obs_dim: int,
    registry: str | Path | None,
    checkpoint_dir: str | Path | None,
) -> Checkpoint:
    """The checkpoint of (env, fitted method), found and verified against its hashes.

    Raises:
        CheckpointNotFoundError: naming the ``potentials.fit`` command that makes it.
    """
    try:
        entry = find_checkpoint(env_id, method, registry, checkpoint_dir)
    except CheckpointNotFoundError as e:
        raise CheckpointNotFoundError(
            f"{e} Make one with: {fit_command(env_id, method, _task(base_id))}"
        ) from None
    if entry is None:
        raise CheckpointNotFoundError(
            f"no {method!r} potential is registered for {env_id}; pass shaping=PATH to "
            "a checkpoint, registry=FILE or checkpoint_dir=DIR, or make one with: "
            f"{fit_command(env_id, method, _task(base_id))}"
        )
    return load_checkpoint(
        entry.path,
        sha256=entry.sha256,
        metadata_sha256=entry.metadata_sha256,
        obs_dim=obs_dim,
        env_id=env_id,
    )


def _constant_potential(
    env_id: str,
    base_id: str,
    obs_dim: int,
    registry: str | Path | None,
    checkpoint_dir: str | Path | None,
    constant: float | None,
) -> ConstantPotential:
    """``phi = constant``, or by default the causal checkpoint's ``phi_mean``.

    Raises:
        UserError: ``constant`` is not a finite number; or the causal checkpoint has no
            ``phi_mean``, naming the command that computes it.
    """
    if constant is not None:
        # numpy scalars count as numbers; a bool is no constant.
        c = float(constant) if isinstance(constant, (float, int, np.number)) else math.nan
        if isinstance(constant, bool) or not math.isfinite(c):
            raise UserError(f"constant= must be a finite number, got {constant!r}.")
        return ConstantPotential(c)
    ckpt = _registered(env_id, CONSTANT_SOURCE, base_id, obs_dim, registry, checkpoint_dir)
    if ckpt.metadata.phi_mean is None:
        raise UserError(
            f"shaping='constant' on {env_id}: its {CONSTANT_SOURCE} checkpoint {ckpt.path} has "
            "no phi_mean (it predates the field); compute it with `python -m "
            f"potentials.phi_mean {ckpt.path}`, or pass constant=C."
        )
    return ConstantPotential(ckpt.metadata.phi_mean, source=ckpt.path, sha256=ckpt.sha256)


def _beta(beta: float | None, method: str | None, base_id: str) -> float:
    if beta is not None:
        return float(beta)
    task = _task(base_id)
    # c is in the causal potential's units, so it is scaled as that potential is.
    method = CONSTANT_SOURCE if method == CONSTANT else method
    if method and task and method in task.beta:
        return task.beta[method]
    return 1.0


def _masked_env(base_id: str, mask: Iterable[int], base_kwargs: dict[str, Any]) -> MaskObservation:
    task = _task(base_id)
    creator, kwargs = _base_creator(base_id, task.requires if task else None)
    # The outer gym.make adds TimeLimit/OrderEnforcing/checker around this factory,
    # so the base env is built bare here: one of each wrapper, not two.
    base = fix_adroit_reward(creator(**{**kwargs, **base_kwargs}), base_id)
    return MaskObservation(base, mask=mask)


def make_base(base_id: str, **kwargs: Any) -> gym.Env:
    """``gym.make`` of a registry's base task as the confounded IDs see it: its package
    imported (Adroit), and the Adroit v1 reward as D4RL has it (see
    :mod:`confounded_envs.wrappers.adroit_reward`). The ``full`` arm and the reference
    scores use it, so the full-state and confounded runs are scored alike."""
    task = _task(base_id)
    _import_requires(base_id, task.requires if task else None)
    return fix_adroit_reward(gym.make(base_id, **kwargs), base_id)


def _shape(
    env: Any,
    wrapper: type[PotentialShapedReward] | type[VectorPotentialShapedReward],
    obs_dim: int,
    env_id: str,
    base_id: str,
    shaping: Shaping,
    beta: float | None,
    gamma_pbrs: float,
    registry: str | Path | None,
    checkpoint_dir: str | Path | None,
    constant: float | None,
) -> Any:
    """Wrap ``env`` in the (single or vector) shaping wrapper; unshaped, in the wrapper
    that still reports the true reward and return in ``info`` (the same keys)."""
    where = (registry, checkpoint_dir, constant)
    potential, method = resolve_shaping(shaping, env_id, base_id, obs_dim, *where)
    if potential is None:
        unshaped = TrueReturnInfo if wrapper is PotentialShapedReward else VectorTrueReturnInfo
        return unshaped(env)
    b = _beta(beta, method, base_id)
    return wrapper(env, potential, beta=b, gamma=gamma_pbrs, env_id=env_id)


def _check_args(beta: float | None, gamma_pbrs: float) -> None:
    """Range-check the PBRS arguments before building anything, shaped or not."""
    check_pbrs_args(0.0 if beta is None else beta, gamma_pbrs)


def _check_steps(max_episode_steps: int | None) -> None:
    """None (the task's limit) or a positive integer: 0 would silently mean the default."""
    steps = max_episode_steps
    if steps is not None and (not is_int(steps) or steps < 1):
        raise UserError(
            f"max_episode_steps must be a positive integer or None (the task's limit), "
            f"got {steps!r}."
        )


def make_confounded(
    base_id: str,
    mask: Iterable[int],
    shaping: Shaping = None,
    beta: float | None = None,
    gamma_pbrs: float = 1.0,
    registry: str | Path | None = None,
    checkpoint_dir: str | Path | None = None,
    constant: float | None = None,
    **base_kwargs: Any,
) -> gym.Env:
    """Entry point of every confounded ID: base env -> MaskObservation -> PotentialShapedReward.

    Args:
        base_id: the Gymnasium task, e.g. ``"Hopper-v5"``.
        mask: 0-based observation dims to hide.
        shaping: ``None``, ``"causal" | "cql" | "trex" | "constant"``, a checkpoint path,
            or a callable ``obs -> float`` on the masked observation. ``"constant"`` is
            ``phi = c`` (no state information; see docs/benchmark.md, "Control arms").
        beta: PBRS scale; defaults to the paper's value for this task and method.
        gamma_pbrs: PBRS discount (the paper uses 1.0).
        registry, checkpoint_dir: user registry file / checkpoint directory.
        constant: the ``c`` of ``shaping="constant"``; default: the causal checkpoint's
            ``phi_mean`` (its mean potential on the task's data), scaled by causal's beta.
        **base_kwargs: passed to the base env (e.g. ``render_mode``).
    """
    _check_args(beta, gamma_pbrs)
    env = _masked_env(base_id, mask, base_kwargs)
    # The ID is derived from the mask actually applied (not taken from the spec), so a
    # mask= override can never pick up the potential of another mask.
    env_id = confounded_id(base_id, env.mask.dims)
    obs_dim = env.mask.visible_dim
    return _shape(
        env,
        PotentialShapedReward,
        obs_dim,
        env_id,
        base_id,
        shaping,
        beta,
        gamma_pbrs,
        registry,
        checkpoint_dir,
        constant,
    )


def make_confounded_vector(
    num_envs: int,
    base_id: str,
    mask: Iterable[int],
    shaping: Shaping = None,
    beta: float | None = None,
    gamma_pbrs: float = 1.0,
    registry: str | Path | None = None,
    checkpoint_dir: str | Path | None = None,
    constant: float | None = None,
    max_episode_steps: int | None = None,
    vectorization: str = "sync",
    autoreset_mode: str | gym.vector.AutoresetMode = gym.vector.AutoresetMode.NEXT_STEP,
    **base_kwargs: Any,
) -> gym.vector.VectorEnv:
    """Vector entry point: masked sub-envs, shaped in one batched potential call.

    ``gym.make_vec(ID, n, vectorization_mode="vector_entry_point", shaping=...)``.
    ``vectorization`` picks ``"sync"`` or ``"async"`` sub-envs; ``autoreset_mode`` is
    Gymnasium's (the shaping follows whichever is chosen).
    """
    _check_args(beta, gamma_pbrs)
    _check_steps(max_episode_steps)
    vec_cls, mode = _vector_options(num_envs, vectorization, autoreset_mode)
    mask = tuple(mask)
    fns = [_SubEnvFactory(base_id, mask, base_kwargs, max_episode_steps) for _ in range(num_envs)]
    envs = vec_cls(fns, autoreset_mode=mode)
    env_id = confounded_id(base_id, sorted(mask))
    obs_dim = box_1d(envs.single_observation_space, env_id).shape[0]
    return _shape(
        envs,
        VectorPotentialShapedReward,
        obs_dim,
        env_id,
        base_id,
        shaping,
        beta,
        gamma_pbrs,
        registry,
        checkpoint_dir,
        constant,
    )


_VECTOR_CLASSES: dict[str, type[gym.vector.VectorEnv]] = {
    "sync": gym.vector.SyncVectorEnv,
    "async": gym.vector.AsyncVectorEnv,
}


def _vector_options(
    num_envs: Any, vectorization: Any, autoreset_mode: Any
) -> tuple[Any, gym.vector.AutoresetMode]:
    """Check ``make_vec``'s arguments; returns (vector env class, autoreset mode)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise UserError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
    if vectorization not in _VECTOR_CLASSES:
        raise UserError(
            f"vectorization must be one of {list(_VECTOR_CLASSES)} (sub-envs in this process "
            f"or in worker processes), got {vectorization!r}."
        )
    try:
        mode = gym.vector.AutoresetMode(autoreset_mode)
    except ValueError:
        valid = [m.value for m in gym.vector.AutoresetMode]
        raise UserError(f"autoreset_mode must be one of {valid}, got {autoreset_mode!r}.") from None
    return _VECTOR_CLASSES[vectorization], mode


class _SubEnvFactory:
    """Picklable factory of one masked, time-limited sub-env (for AsyncVectorEnv)."""

    def __init__(
        self,
        base_id: str,
        mask: tuple[int, ...],
        base_kwargs: dict[str, Any],
        max_episode_steps: int | None,
    ):
        self.args = (base_id, mask, base_kwargs, max_episode_steps)

    def __call__(self) -> gym.Env:
        base_id, mask, base_kwargs, steps = self.args
        env = _masked_env(base_id, mask, base_kwargs)
        steps = steps or (t.max_episode_steps if (t := _task(base_id)) else None)
        return gym.wrappers.TimeLimit(env, steps) if steps else env


def register_confounded(
    base_id: str,
    mask: Iterable[int],
    max_episode_steps: int | None = None,
    validate: bool = True,
) -> str:
    """Register ``Confounded<base_id>-mask<dims>`` and return the ID.

    Works for any 1-D Box task, not only the 18 of the paper. The mask is
    validated against the base task's observation space (built once when the
    task is not in ``registry.yaml``), so a bad mask or a space that cannot be
    masked fails here, not at ``gym.make``.

    Raises:
        UserError: the base task's observation space is not a 1-D Box; the mask is out
            of range, repeats a dim, or hides everything; ``max_episode_steps`` < 1.
    """
    _check_steps(max_episode_steps)
    mask = list(mask)
    task = _task(base_id)
    steps: int | None
    if task is not None:
        dims = validate_mask(mask, task.obs_dim)
        steps = max_episode_steps or task.max_episode_steps
    else:
        probe = gym.make(base_id)
        try:
            space = box_1d(probe.observation_space, base_id)
            dims = validate_mask(mask, space.shape[0])
            spec_steps = probe.spec.max_episode_steps if probe.spec is not None else None
            steps = max_episode_steps or spec_steps
        finally:
            probe.close()
    env_id = confounded_id(base_id, dims)
    if env_id not in gym.registry:
        gym.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            vector_entry_point=VECTOR_ENTRY_POINT,
            max_episode_steps=steps,
            kwargs={"base_id": base_id, "mask": list(dims)},
        )
    return env_id


def register_all() -> list[str]:
    """Register every (task, mask) of the package registry; returns the IDs."""
    ids = []
    for base_id, task in package_registry().tasks.items():
        for mask in task.masks:
            ids.append(register_confounded(base_id, mask))
    return ids


def registered_ids() -> list[str]:
    """The IDs of ``registry.yaml``, in its order."""
    return [confounded_id(b, m) for b, t in package_registry().tasks.items() for m in t.masks]
