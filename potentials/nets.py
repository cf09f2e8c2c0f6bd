"""Networks shared by every potential method, and their export to checkpoint tensors.

- :class:`HeadsMLP`: K same-shaped ReLU MLPs (twin V, twin Q, one reward net)
  stored as stacked weights, so all heads run in one batched matmul per layer.
- :class:`TanhGaussian`: a Gaussian over pre-tanh values, conditioned on its
  input: the behaviour policy ``P(x|s)`` (on tanh-squashed actions), the SAC/CQL
  actor, and (without the tanh) the state-difference model ``P(s' - s | s, x)``.

Both export to the checkpoint layout of ``confounded_envs.potential``
(``{prefix}.{i}.weight`` in torch ``(out, in)`` order).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

__all__ = ["HeadsMLP", "TanhGaussian", "mlp", "export_sequential", "polyak_update"]

LOG_STD_BOUNDS = (-5.0, 2.0)


def mlp(in_dim: int, out_dim: int, hidden: int, layers: int) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden``."""
    mods: list[nn.Module] = []
    d = in_dim
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out_dim))
    return nn.Sequential(*mods)


def export_sequential(net: nn.Sequential, prefix: str) -> dict[str, np.ndarray]:
    """Tensors of the Linear layers of ``net`` as ``{prefix}.{i}.weight|bias``."""
    linears = [m for m in net if isinstance(m, nn.Linear)]
    out = {}
    for i, lin in enumerate(linears):
        out[f"{prefix}.{i}.weight"] = lin.weight.detach().cpu().numpy()
        out[f"{prefix}.{i}.bias"] = lin.bias.detach().cpu().numpy()
    return out


EVAL_CHUNK = 1024
"""rows a no-grad :class:`HeadsMLP` call evaluates at a time (0: all at once)"""

TRANSPOSED_OUTPUT = True
"""a no-grad :class:`HeadsMLP` call computes its scalar output layer transposed"""


class HeadsMLP(nn.Module):
    """K ReLU MLPs with scalar outputs, evaluated together: ``(B, D) -> (K, B)``.

    Why stacked weights and ``baddbmm``: twin networks evaluated one after the
    other cost two passes of kernel launches and memory traffic; one batched
    matmul per layer does both heads at once. The same layout runs the
    ``(1 + K_alt) * B`` rows of the causal target in a single call.
    """

    def __init__(self, in_dim: int, heads: int, hidden: int, layers: int):
        super().__init__()
        sizes = [in_dim] + [hidden] * layers + [1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.empty(heads, a, b)
            bias = torch.empty(heads, 1, b)
            for k in range(heads):  # nn.Linear's default init, per head
                lin = nn.Linear(a, b)
                w[k] = lin.weight.detach().T
                bias[k, 0] = lin.bias.detach()
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(bias))
        self.heads = heads

    def forward(self, x: torch.Tensor, dtype: torch.dtype | None = None) -> torch.Tensor:
        """``(B, D) -> (K, B)``; ``dtype=torch.bfloat16`` runs the matmuls in bf16.

        Why a dtype argument rather than ``torch.autocast``: autocast re-dispatches
        every op and, with the broadcast input, missed the AMX bf16 kernels here
        (no speed-up); casting the weights (~100k numbers) per call costs little.
        Only for no-grad evaluation (the causal targets).
        """
        if not torch.is_grad_enabled() and EVAL_CHUNK and len(x) > EVAL_CHUNK:
            # Why chunks: the causal target's 26 x 1028 rows through 4 layers of 128 leave
            # the caches; 1024-row pieces with in-place ReLUs ran 1.32x faster per CPU-second
            # (docs/performance.md). Only without grad: the chunks' graphs would cost more.
            parts = [self._forward(x[i : i + EVAL_CHUNK], dtype, inplace=True)
                     for i in range(0, len(x), EVAL_CHUNK)]  # fmt: skip
            return torch.cat(parts, dim=1)
        return self._forward(x, dtype, inplace=False)

    def _forward(self, x: torch.Tensor, dtype: torch.dtype | None, inplace: bool) -> torch.Tensor:
        h = x.unsqueeze(0).expand(self.heads, *x.shape)
        if dtype is not None:
            h = h.to(dtype).contiguous()
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if dtype is not None:
                w, b = w.to(dtype), b.to(dtype)
            if i == n - 1 and TRANSPOSED_OUTPUT and not torch.is_grad_enabled():
                # Why transposed: (K, B, H) @ (K, H, 1) is a GEMM with N = 1, which runs at a
                # few GFLOP/s; (K, 1, H) @ (K, H, B) is the same sums with N = B (a target
                # call 1.10x faster, docs/performance.md). Not with grad: there the
                # backward of the transposed form lost more than the forward gained.
                h = torch.baddbmm(b, w.transpose(1, 2), h.transpose(1, 2)).squeeze(1)
            else:
                h = torch.baddbmm(b, h, w)
                h = h.squeeze(-1) if i == n - 1 else h.relu_() if inplace else torch.relu(h)
        return h.float() if dtype is not None else h

    def export(self, names: list[str]) -> dict[str, np.ndarray]:
        out = {}
        for k, name in enumerate(names):
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                out[f"{name}.{i}.weight"] = w[k].detach().T.contiguous().cpu().numpy()
                out[f"{name}.{i}.bias"] = b[k, 0].detach().cpu().numpy()
        return out


class TanhGaussian(nn.Module):
    """Diagonal Gaussian ``N(mu(c), sigma(c))`` over ``u``, optionally squashed ``x = tanh(u)``.

    ``log_prob(c, x)`` is the density of ``x`` itself (with the tanh Jacobian
    when squashed), which is what ``P(x|s)`` in the causal target needs.
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int, layers: int, squash: bool):
        super().__init__()
        self.net = mlp(in_dim, 2 * out_dim, hidden, layers)
        self.out_dim = out_dim
        self.squash = squash

    def dist(self, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_std = self.net(c).chunk(2, dim=-1)
        return mu, log_std.clamp(*LOG_STD_BOUNDS)

    def log_prob_from(self, mu, log_std, x: torch.Tensor) -> torch.Tensor:
        """Log density of ``x`` given the distribution's parameters (broadcasting)."""
        if self.squash:
            x = x.clamp(-1 + 1e-6, 1 - 1e-6)
            u = torch.atanh(x)
        else:
            u = x
        z = (u - mu) * torch.exp(-log_std)
        lp = (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        if self.squash:
            lp = lp - torch.log1p(-x.pow(2) + 1e-6).sum(-1)
        return lp

    def log_prob(self, c: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.log_prob_from(*self.dist(c), x)

    def box_mass_from(self, mu, log_std, x: torch.Tensor, radius: float) -> torch.Tensor:
        """Probability of the box ``[x - radius, x + radius]`` (every dim; cut at the
        action bounds when squashed), given the distribution's parameters.

        The dims are independent, so the mass is the product of one Gaussian interval
        per dim, taken before the tanh (which is monotone): ``[atanh(x - r), atanh(x + r)]``,
        open to infinity where the box reaches a bound.

        Example:
            >>> import torch
            >>> g = TanhGaussian(1, 1, 4, 1, squash=False)
            >>> zero = torch.zeros(1, 1)
            >>> round(float(g.box_mass_from(zero, zero, zero, 1.0)), 4)  # N(0, 1) in [-1, 1]
            0.6827
        """
        lo, hi = x - radius, x + radius
        if self.squash:  # tanh is monotone; the box's part beyond a bound maps to +-inf
            lo = torch.where(lo <= -1.0, -torch.inf, torch.atanh(lo.clamp(-1 + 1e-7, 1 - 1e-7)))
            hi = torch.where(hi >= 1.0, torch.inf, torch.atanh(hi.clamp(-1 + 1e-7, 1 - 1e-7)))
        scale = math.sqrt(2.0) * log_std.exp()
        per_dim = 0.5 * (torch.erf((hi - mu) / scale) - torch.erf((lo - mu) / scale))
        return per_dim.clamp(0.0, 1.0).prod(-1)

    def sample(self, c: torch.Tensor, n: int | None = None, generator=None):
        """Reparametrised sample(s) and their log densities; ``n`` adds a leading axis."""
        mu, log_std = self.dist(c)
        shape = (n, *mu.shape) if n else mu.shape
        # Draw on the generator's device (the trainer's generator is on the CPU), then move.
        dev = generator.device if generator is not None else mu.device
        eps = torch.randn(shape, generator=generator, device=dev, dtype=mu.dtype).to(mu.device)
        u = mu + log_std.exp() * eps
        x = torch.tanh(u) if self.squash else u
        return x, self.log_prob_from(mu, log_std, x)


@torch.no_grad()
def polyak_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    for t, o in zip(target.parameters(), online.parameters(), strict=True):
        t.lerp_(o, tau)
