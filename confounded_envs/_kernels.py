"""Compiled single-row forward of stacked ReLU MLP heads (the single-env hot path).

One env step evaluates the potential on one observation. There numpy's cost is
its per-call overhead (about 1 us a call, ~20 calls for twin 4x128 nets), not
the arithmetic; a compiled loop does the same maths in one call. Batches go
through numpy/BLAS instead (faster from a few rows on). Both paths are tested
to agree. Without numba the numpy path is used for single rows too.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency, but stay usable without it
    numba = None

__all__ = ["HAVE_NUMBA", "heads_row"]

HAVE_NUMBA = numba is not None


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


heads_row = numba.njit(cache=True, fastmath=False)(_heads_row) if HAVE_NUMBA else None
