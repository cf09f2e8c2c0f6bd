"""Potentials: functions of the masked observation used for reward shaping.

A potential maps a batch of observations ``(B, obs_dim)`` to ``(B,)`` values.
:class:`MLPPotential` evaluates a checkpoint's networks in numpy (no torch in
the env's hot path; single rows through a compiled kernel, see ``_kernels``);
:class:`FunctionPotential` adapts a user's ``obs -> float`` callable;
:class:`ConstantPotential` is ``phi = c`` (the ``shaping="constant"`` control).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol, Union, cast

import numpy as np

from confounded_envs import _kernels
from confounded_envs.checkpoints import Checkpoint, CheckpointError, CheckpointMetadata
from confounded_envs.errors import UserError

__all__ = [
    "Potential",
    "PotentialLike",
    "MLPPotential",
    "FunctionPotential",
    "ConstantPotential",
    "NotAPotentialError",
    "as_potential",
]


class NotAPotentialError(UserError, TypeError):
    """An object that is no potential was given as one (a TypeError too, as it was)."""


class Potential(Protocol):
    """Batched potential: ``(B, obs_dim) -> (B,)``.

    A user's callable is treated as a scalar ``obs -> float`` function unless it
    has ``batched = True``, in which case it is called once per batch.
    """

    batched: bool

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


class FunctionPotential:
    """Wrap a scalar ``obs -> float`` callable as a batched :class:`Potential`."""

    batched = True

    def __init__(self, fn: Callable[[np.ndarray], float]):
        self.fn = fn

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.fromiter((float(self.fn(o)) for o in obs), dtype=np.float64, count=len(obs))


class ConstantPotential:
    """``phi(s) = c`` for every state: shaping without state information.

    Under the shaping wrappers' rule ``phi = 0`` at a termination, it adds
    ``beta (gamma - 1) c`` per non-terminal step and ``-beta c`` at a fall (see
    docs/benchmark.md, "Control arms"). ``source``/``sha256`` name the causal
    checkpoint whose ``phi_mean`` gave ``c`` (None when ``c`` was given).
    """

    batched = True

    def __init__(self, value: float, source: Path | None = None, sha256: str | None = None):
        self.value = float(value)
        self.source, self.sha256 = source, sha256

    def row(self, obs: np.ndarray) -> float:
        """The potential of one observation: ``c``."""
        return self.value

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.full(len(obs), self.value)


def _layers(tensors: dict[str, np.ndarray], prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(weight (out, in), bias)]`` of the MLP stored under ``prefix``."""
    layers, i = [], 0
    while f"{prefix}.{i}.weight" in tensors:
        layers.append((tensors[f"{prefix}.{i}.weight"], tensors[f"{prefix}.{i}.bias"]))
        i += 1
    if not layers:
        raise CheckpointError(f"checkpoint has no tensors named '{prefix}.0.weight'")
    return layers


class _StackedHeads:
    """K same-shaped ReLU MLP heads with one output each, run together.

    Weights are stacked so each layer is one numpy call for all heads:
    ``w1 (D, K*H)``, ``ws (L, K, H, H)``, ``wo (K, H)``, in ``(in, out)`` layout.
    An input affine map ``x -> (x - shift) * scale`` is folded into ``w1``.
    """

    def __init__(self, heads, shift: np.ndarray, scale: np.ndarray, reduce: str):
        shapes = {tuple(w.shape for w, _ in h) for h in heads}
        if len(shapes) != 1:
            raise CheckpointError(
                f"potential heads must share one architecture, got {sorted(shapes)}"
            )
        depth, hdim = len(heads[0]), heads[0][0][0].shape[0]
        if depth < 2 or heads[0][-1][0].shape[0] != 1:
            raise CheckpointError("each head must be an MLP with >= 1 hidden layer and one output")
        if reduce not in ("min", "mean"):
            raise CheckpointError(f"unknown reduce {reduce!r} in the checkpoint's network spec")
        w1 = np.concatenate([h[0][0].T for h in heads], axis=1).astype(np.float64)
        b1 = np.concatenate([h[0][1] for h in heads]).astype(np.float64)
        self.b1 = (b1 - (shift * scale) @ w1).astype(np.float32)
        self.w1 = (scale[:, None] * w1).astype(np.float32)
        k = len(heads)
        self.ws = np.array(
            [[h[d][0].T for h in heads] for d in range(1, depth - 1)], dtype=np.float32
        ).reshape(depth - 2, k, hdim, hdim)
        self.bs = np.array(
            [[h[d][1] for h in heads] for d in range(1, depth - 1)], dtype=np.float32
        ).reshape(depth - 2, k, hdim)
        self.wo = np.array([h[-1][0][0] for h in heads], dtype=np.float32)
        self.bo = np.array([h[-1][1][0] for h in heads], dtype=np.float32)
        self.k, self.hdim, self.use_min = k, hdim, reduce == "min"

    def batch(self, x: np.ndarray) -> np.ndarray:
        """``(B, D) -> (B,)``: one compiled call when numba and scipy are there, else numpy."""
        if _kernels.heads_batch is None:
            return self.numpy_batch(x)
        out = np.empty(len(x), np.float32)
        return _kernels.heads_batch(
            np.ascontiguousarray(x, dtype=np.float32),
            self.w1,
            self.b1,
            self.ws,
            self.bs,
            self.wo,
            self.bo,
            self.use_min,
            out,
        )

    def numpy_batch(self, x: np.ndarray) -> np.ndarray:
        """``(B, D) -> (B,)`` through numpy/BLAS, a call per layer (the reference path)."""
        h = x.astype(np.float32) @ self.w1
        h += self.b1
        np.maximum(h, 0.0, out=h)
        h = h.reshape(len(x), self.k, self.hdim).transpose(1, 0, 2)  # (K, B, H)
        for w, b in zip(self.ws, self.bs, strict=True):
            h = h @ w
            h += b[:, None, :]
            np.maximum(h, 0.0, out=h)
        out = (h @ self.wo[:, :, None])[:, :, 0] + self.bo[:, None]  # (K, B)
        return out.min(axis=0) if self.use_min else out.mean(axis=0)

    def row(self, x: np.ndarray) -> float:
        """One ``(D,)`` row; compiled when numba is available."""
        if _kernels.heads_row is None:
            return float(self.batch(x[None])[0])
        return float(
            _kernels.heads_row(
                x.astype(np.float32),
                self.w1,
                self.b1,
                self.ws,
                self.bs,
                self.wo,
                self.bo,
                self.use_min,
            )
        )


class MLPPotential:
    """A checkpoint's potential, evaluated in numpy.

    ``network`` in the metadata says how the tensors combine:

    - ``heads``: tensor prefixes of ReLU MLPs with one output each
      (``{head}.{i}.weight`` in torch ``(out, in)`` layout);
    - ``reduce``: ``"min"`` (twin value nets) or ``"mean"`` over heads;
    - ``actor`` (optional): prefix of a tanh-Gaussian policy MLP giving
      ``[mean, log_std]``; then each head is a Q(s, x) on ``[s, x]`` and the
      potential is ``E_{x ~ pi(s)} reduce_heads Q(s, x)``, estimated with the
      fixed standard-normal samples in the tensor named by ``action_noise``
      (so the potential is deterministic);
    - ``clip`` (optional): ``[lo, hi]`` bounds applied to the output.

    Observations are normalised with the checkpoint's ``obs_mean``/``obs_std``.

    The potential keeps its provenance: ``source`` (the weights file), ``sha256``
    (the hash it was verified against on load) and ``metadata``, so what shaped a run
    is read from the potential itself, never looked up again.

    Example:
        >>> pot = MLPPotential(load_checkpoint("causal.safetensors"))  # doctest: +SKIP
        >>> pot(obs_batch).shape  # doctest: +SKIP
        (8,)
        >>> pot.source.name, pot.metadata.method  # doctest: +SKIP
        ('causal.safetensors', 'causal')
    """

    batched = True

    def __init__(self, ckpt: Checkpoint):
        meta, t, net = ckpt.metadata, ckpt.tensors, ckpt.metadata.network
        self.source: Path = ckpt.path
        self.sha256: str = ckpt.sha256
        self.metadata: CheckpointMetadata = meta
        self.obs_dim = meta.obs_dim
        try:
            self._build(meta, t, net)
        except (ValueError, KeyError, IndexError) as e:
            # A tensor missing or misshapen for the network spec: name the file, not numpy.
            raise CheckpointError(
                f"{ckpt.path}: its tensors do not form the network its metadata describes "
                f"({type(e).__name__}: {e}); restore the pair or re-fit it."
            ) from None

    def _build(self, meta: CheckpointMetadata, t: dict[str, np.ndarray], net: dict) -> None:
        mean = np.asarray(meta.obs_mean, dtype=np.float64)
        inv_std = 1.0 / np.asarray(meta.obs_std, dtype=np.float64)
        self.obs_dim = len(mean)
        heads = [_layers(t, h) for h in net["heads"]]
        self.clip = net.get("clip")
        self.actor: list[tuple[np.ndarray, np.ndarray]] | None = None
        if net.get("actor"):
            # Q heads see [normalised obs, action]; only the obs part is normalised.
            self.noise = t[net["action_noise"]].astype(np.float32)  # (K, act_dim)
            act_dim = self.noise.shape[1]
            shift = np.concatenate([mean, np.zeros(act_dim)])
            scale = np.concatenate([inv_std, np.ones(act_dim)])
            self.heads = _StackedHeads(heads, shift, scale, net.get("reduce", "mean"))
            self.actor = [(np.ascontiguousarray(w.T), b) for w, b in _layers(t, net["actor"])]
            self.mean, self.inv_std = mean.astype(np.float32), inv_std.astype(np.float32)
            self.log_std_bounds = tuple(net.get("log_std_bounds", (-5.0, 2.0)))
        else:
            self.heads = _StackedHeads(heads, mean, inv_std, net.get("reduce", "mean"))

    def row(self, obs: np.ndarray) -> float:
        """The potential of one ``(obs_dim,)`` observation (the single-env hot path)."""
        if self.actor is not None or self.clip is not None:
            return float(self(obs[None])[0])
        return self.heads.row(obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(B, obs_dim) -> (B,)``; a single observation goes through :meth:`row`.

        Raises:
            UserError: ``obs`` is not a ``(B, obs_dim)`` batch (the compiled kernels would
                fail on it with a numba typing error).
        """
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise UserError(
                f"a potential takes a batch of shape (B, {self.obs_dim}), got shape "
                f"{obs.shape}; for one observation use potential.row(obs) or potential(obs[None])"
            )
        if self.actor is not None:
            v = self._expected_q(obs)
        elif len(obs) == 1:
            v = np.array([self.heads.row(obs[0])])
        else:
            v = self.heads.batch(obs).astype(np.float64)
        if self.clip is not None:
            v = np.clip(v, self.clip[0], self.clip[1])
        return v

    def _expected_q(self, obs: np.ndarray) -> np.ndarray:
        assert self.actor is not None  # only called for actor-critic checkpoints
        x = (obs.astype(np.float32) - self.mean) * self.inv_std
        for w, b in self.actor[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        w, b = self.actor[-1]
        out = x @ w + b
        act_dim = self.noise.shape[1]
        mu, log_std = out[:, :act_dim], np.clip(out[:, act_dim:], *self.log_std_bounds)
        acts = np.tanh(mu[:, None, :] + np.exp(log_std)[:, None, :] * self.noise[None])
        k = self.noise.shape[0]
        xs = np.repeat(obs[:, None, :].astype(np.float32), k, axis=1)
        q = self.heads.batch(np.concatenate([xs, acts], axis=-1).reshape(len(obs) * k, -1))
        return q.reshape(len(obs), k).mean(axis=1).astype(np.float64)


PotentialLike = Union["Potential", Callable[[np.ndarray], float], "Checkpoint"]
"""What the shaping wrappers accept as a potential (see :func:`as_potential`)."""


def as_potential(obj: PotentialLike) -> Potential:
    """Turn a checkpoint, a batched potential or a scalar callable into a :class:`Potential`."""
    if isinstance(obj, Checkpoint):
        return MLPPotential(obj)
    if getattr(obj, "batched", False):
        return cast(Potential, obj)
    if callable(obj):
        return FunctionPotential(cast(Callable[[np.ndarray], float], obj))
    raise NotAPotentialError(
        f"cannot use {type(obj).__name__} as a potential; pass a Checkpoint, a batched "
        "potential (obs (B, d) -> (B,)) or a callable obs -> float."
    )
