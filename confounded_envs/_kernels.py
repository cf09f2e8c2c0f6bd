"""Compiled forwards of stacked ReLU MLP heads (the potential's hot paths).

One env step evaluates the potential on one observation. There numpy's cost is
its per-call overhead (about 1 us a call, ~20 calls for twin 4x128 nets), not
the arithmetic; a compiled loop does the same maths in one call (``heads_row``).
A small batch (a vector env's 8 rows) is still dominated by those calls, so
``heads_batch`` runs the layers' matrix products through BLAS from inside one
compiled call (numba's ``np.dot`` needs scipy's BLAS); on the benchmark's twin
4x128 nets it took 20 us for 8 rows against 36 us for the numpy path.
Both are tested to agree with the numpy path, which is used without numba
(or, for batches, without scipy).

numba and scipy load (and the kernels compile, from numba's cache) when a potential
first asks for ``heads_row`` or ``heads_batch``, not at ``import confounded_envs``:
together they cost about 0.8 s, paid by every process that imports the package (each
``AsyncVectorEnv`` worker among them), most of which never evaluate a potential.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["HAVE_NUMBA", "heads_batch", "heads_row"]

HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def _heads_row(x, w1, b1, ws, bs, wo, bo, use_min):  # pragma: no cover - compiled
    """x (D,), w1 (D, K*H), b1 (K*H,), ws (L, K, H, H), bs (L, K, H), wo (K, H), bo (K,)."""
    k_heads, hdim = wo.shape
    h = np.empty(hdim, np.float32)
    g = np.empty(hdim, np.float32)
    acc = np.float32(np.inf) if use_min else np.float32(0.0)
    for k in range(k_heads):
        for j in range(hdim):
            s = b1[k * hdim + j]
            for i in range(x.shape[0]):
                s += x[i] * w1[i, k * hdim + j]
            h[j] = 0.0 if s <= 0 else s  # NaN stays NaN, as with np.maximum
        for layer in range(ws.shape[0]):
            for j in range(hdim):
                g[j] = bs[layer, k, j]
            for i in range(hdim):
                hi = h[i]
                if hi != 0.0:  # ReLU zeros are common; skip their row of W
                    for j in range(hdim):
                        g[j] += hi * ws[layer, k, i, j]
            for j in range(hdim):
                h[j] = 0.0 if g[j] <= 0 else g[j]
        s = bo[k]
        for i in range(hdim):
            s += h[i] * wo[k, i]
        if s != s:  # NaN in, NaN out (as np.min does on the batch path)
            return s
        if use_min:
            acc = min(acc, s)
        else:
            acc += s / k_heads
    return acc


def _relu_bias(h, b, offset):  # pragma: no cover - compiled
    """In place: ``h = relu(h + b[offset:offset + H])``, NaN kept (as np.maximum)."""
    for r in range(h.shape[0]):
        for j in range(h.shape[1]):
            v = h[r, j] + b[offset + j]
            h[r, j] = 0.0 if v <= 0 else v  # NaN stays NaN, as in _heads_row


def _heads_batch(x, w1, b1, ws, bs, wo, bo, use_min, out):  # pragma: no cover - compiled
    """x (B, D) float32 -> out (B,): the heads of ``_heads_row``, layer products via BLAS."""
    k_heads, hdim = wo.shape
    h1 = np.dot(x, w1)
    for r in range(x.shape[0]):
        out[r] = np.inf if use_min else 0.0
    for k in range(k_heads):
        h = np.ascontiguousarray(h1[:, k * hdim : (k + 1) * hdim])
        _relu_bias_c(h, b1, k * hdim)
        for layer in range(ws.shape[0]):
            h = np.dot(h, ws[layer, k])
            _relu_bias_c(h, bs[layer, k], 0)
        for r in range(x.shape[0]):
            s = bo[k]
            for i in range(hdim):
                s += h[r, i] * wo[k, i]
            if use_min:  # NaN in, NaN out (as np.min on the numpy path)
                out[r] = s if (s != s or s < out[r]) else out[r]
            else:
                out[r] += s / k_heads
    return out


def _has_scipy_blas() -> bool:
    try:
        import scipy.linalg.cython_blas  # noqa: F401
    except ImportError:
        return False
    return True


def _compile_row() -> Callable[..., Any] | None:
    if not HAVE_NUMBA:  # pragma: no cover - numba is a dependency, but stay usable without it
        return None
    import numba

    return numba.njit(cache=True, fastmath=False)(_heads_row)


def _compile_batch() -> Callable[..., Any] | None:
    if not HAVE_NUMBA or not _has_scipy_blas():
        return None
    import numba

    global _relu_bias_c
    _relu_bias_c = numba.njit(cache=True)(_relu_bias)
    return numba.njit(cache=True)(_heads_batch)


_relu_bias_c: Any = None  # the compiled _relu_bias that _heads_batch calls
# Declared, not bound: the first read goes to __getattr__, which binds them.
heads_row: Callable[..., Any] | None
heads_batch: Callable[..., Any] | None
_LAZY = {"heads_row": _compile_row, "heads_batch": _compile_batch}


def __getattr__(name: str) -> Any:
    """``heads_row`` / ``heads_batch``: compiled on first use, then plain module globals.

    Typed as plain callables (or None without numba, or for batches without scipy's BLAS):
    numba's Dispatcher is an implementation detail here.
    """
    if name in _LAZY:
        value = _LAZY[name]()
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
