"""Potentials: functions of the masked observation used for reward shaping.

A potential maps a batch of observations ``(B, obs_dim)`` to ``(B,)`` values.
:class:`MLPPotential` evaluates a checkpoint's networks with plain numpy
matrix products (no torch in the env's hot path); :class:`FunctionPotential`
adapts a user's ``obs -> float`` callable.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from confounded_envs.checkpoints import Checkpoint

__all__ = ["Potential", "MLPPotential", "FunctionPotential", "as_potential"]


class Potential(Protocol):
    """Batched potential: ``(B, obs_dim) -> (B,)``."""

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


class FunctionPotential:
    """Wrap a scalar ``obs -> float`` callable as a batched :class:`Potential`."""

    def __init__(self, fn: Callable[[np.ndarray], float]):
        self.fn = fn

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.fromiter((float(self.fn(o)) for o in obs), dtype=np.float64, count=len(obs))


def _layers(tensors: dict[str, np.ndarray], prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    layers, i = [], 0
    while f"{prefix}.{i}.weight" in tensors:
        w, b = tensors[f"{prefix}.{i}.weight"], tensors[f"{prefix}.{i}.bias"]
        layers.append((w, b))
        i += 1
    if not layers:
        raise ValueError(f"checkpoint has no tensors named '{prefix}.0.weight'")
    return layers


def _fuse(heads: list[list[tuple[np.ndarray, np.ndarray]]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Fuse same-shaped heads into one wider MLP: first layer stacked, the rest block-diagonal.

    Why: the single-env hot path evaluates one row at a time, where the cost is
    the number of numpy calls, not the flops. Two fused 128-wide heads cost one
    call per layer instead of two.
    """
    fused = []
    for depth in range(len(heads[0])):
        ws = [h[depth][0] for h in heads]  # torch layout (out, in)
        bs = [h[depth][1] for h in heads]
        if depth == 0:
            w = np.concatenate(ws, axis=0)
        else:
            out = sum(x.shape[0] for x in ws)
            inp = sum(x.shape[1] for x in ws)
            w = np.zeros((out, inp), dtype=np.float32)
            r = c = 0
            for x in ws:
                w[r : r + x.shape[0], c : c + x.shape[1]] = x
                r, c = r + x.shape[0], c + x.shape[1]
        fused.append((np.ascontiguousarray(w.T), np.concatenate(bs)))
    return fused


def _mlp(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """ReLU MLP with weights stored as (in, out)."""
    for wt, b in layers[:-1]:
        x = x @ wt
        x += b
        np.maximum(x, 0.0, out=x)
    wt, b = layers[-1]
    x = x @ wt
    x += b
    return x


class MLPPotential:
    """A checkpoint's potential, evaluated in numpy.

    ``network`` in the metadata says how the tensors combine:

    - ``heads``: tensor prefixes of ReLU MLPs with one output each
      (``{head}.{i}.weight`` in torch ``(out, in)`` layout);
    - ``reduce``: ``"min"`` (twin value nets) or ``"mean"`` over heads;
    - ``actor`` (optional): prefix of a tanh-Gaussian policy MLP giving
      ``[mean, log_std]``; then each head is a Q(s, x) and the potential is
      ``E_{x ~ pi(s)} reduce_heads Q(s, x)``, estimated with the fixed standard
      normal samples in the tensor named by ``action_noise`` (deterministic);
    - ``clip`` (optional): ``[lo, hi]`` bounds applied to the output.

    Example:
        >>> pot = MLPPotential.from_checkpoint(load_checkpoint("causal.safetensors"))  # doctest: +SKIP
        >>> pot(obs_batch).shape  # doctest: +SKIP
        (8,)
    """

    def __init__(self, ckpt: Checkpoint):
        meta, t = ckpt.metadata, ckpt.tensors
        net = meta.network
        self.obs_dim = meta.obs_dim
        self.mean = np.asarray(meta.obs_mean, dtype=np.float32)
        self.inv_std = (1.0 / np.asarray(meta.obs_std, dtype=np.float32)).astype(np.float32)
        heads = [_layers(t, h) for h in net["heads"]]
        self.n_heads = len(heads)
        self.reduce = net.get("reduce", "mean")
        if self.reduce not in ("min", "mean"):
            raise ValueError(f"unknown reduce {self.reduce!r} in checkpoint network spec")
        self.layers = _fuse(heads)
        self.clip = net.get("clip")
        self.actor = None
        if net.get("actor"):
            self.actor = [(np.ascontiguousarray(w.T), b) for w, b in _layers(t, net["actor"])]
            self.noise = t[net["action_noise"]].astype(np.float32)  # (K, act_dim)
            self.log_std_bounds = tuple(net.get("log_std_bounds", (-5.0, 2.0)))

    @classmethod
    def from_checkpoint(cls, ckpt: Checkpoint) -> MLPPotential:
        return cls(ckpt)

    def _heads(self, x: np.ndarray) -> np.ndarray:
        out = _mlp(x, self.layers)  # (B, n_heads)
        return out.min(axis=1) if self.reduce == "min" else out.mean(axis=1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, dtype=np.float32) - self.mean) * self.inv_std
        if self.actor is None:
            v = self._heads(x)
        else:
            v = self._expected_q(x)
        if self.clip is not None:
            v = np.clip(v, self.clip[0], self.clip[1])
        return v.astype(np.float64)

    def _expected_q(self, x: np.ndarray) -> np.ndarray:
        out = _mlp(x, self.actor)
        act_dim = self.noise.shape[1]
        mu, log_std = out[:, :act_dim], np.clip(out[:, act_dim:], *self.log_std_bounds)
        # (B, K, act_dim) actions from the fixed noise: a deterministic Monte Carlo estimate.
        acts = np.tanh(mu[:, None, :] + np.exp(log_std)[:, None, :] * self.noise[None])
        k = self.noise.shape[0]
        xs = np.repeat(x[:, None, :], k, axis=1)
        q = self._heads(np.concatenate([xs, acts], axis=-1).reshape(len(x) * k, -1))
        return q.reshape(len(x), k).mean(axis=1)


def as_potential(obj: Potential | Callable[[np.ndarray], float] | Checkpoint) -> Potential:
    """Turn a checkpoint, a batched potential or a scalar callable into a :class:`Potential`."""
    if isinstance(obj, Checkpoint):
        return MLPPotential(obj)
    if isinstance(obj, (MLPPotential, FunctionPotential)):
        return obj
    if callable(obj):
        return FunctionPotential(obj)
    raise TypeError(f"cannot use {type(obj).__name__} as a potential")
