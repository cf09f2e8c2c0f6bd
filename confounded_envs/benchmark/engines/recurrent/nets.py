"""The recurrent engine's networks: N seeds' GRU encoders and SAC heads, stacked.

As in the batched engine (``engines/batched/nets.py``) every parameter has the seed on
dimension 0 and each seed's slice is drawn from its own generator, so a seed's nets do
not depend on which seeds share the stack.

An *encoder* reads the history one step at a time: the input at step ``i`` is
``x_i = (o_i, a_{i-1}, r_{i-1})`` (zeros for the action and reward before an episode's
first step), embedded by ``Linear(d, E)`` and a ReLU, then a GRU cell of ``H`` units
(PyTorch's ``nn.GRUCell`` equations, with its ``U(+-1/sqrt(H))`` init) gives the summary
``h_i``. The actor and the critic each have their own encoder (Ni et al. 2022,
"Recurrent model-free RL can be a strong baseline for many POMDPs": sharing one
encoder between them destabilises learning); the critic's two Q heads share its encoder.

- :class:`RecurrentActor`: encoder, then the batched engine's squashed-Gaussian
  :class:`Actor` on ``h_i``;
- :class:`RecurrentCritic`: encoder, then the batched engine's :class:`TwinCritic` on
  ``(h_i, a_i)``.

:func:`encode` runs several encoders of the same shape over one input sequence as one
stack (one matmul a step for all of them), which is most of an update's cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from confounded_envs.benchmark.engines.batched.nets import Actor, StackedLinear, TwinCritic

__all__ = [
    "EMBED_DIM", "HIDDEN_DIM", "StackedGRU", "RecurrentActor", "RecurrentCritic", "encode",
    "input_dim",
]  # fmt: skip

# Ni et al. 2022's sizes for MuJoCo-scale tasks (a 128-unit GRU); the paper gives none.
EMBED_DIM, HIDDEN_DIM = 128, 128


def input_dim(obs_dim: int, act_dim: int) -> int:
    """Size of one encoder input ``(o_i, a_{i-1}, r_{i-1})``."""
    return obs_dim + act_dim + 1


class StackedGRU(nn.Module):
    """``n`` independent encoders: ``Linear(d, E)``, ReLU, then a GRU cell of ``H`` units."""

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        in_dim: int,
        embed: int = EMBED_DIM,
        hidden: int = HIDDEN_DIM,
    ):
        super().__init__()
        self.hidden = hidden
        self.embed = StackedLinear(generators, in_dim, embed)
        bound = 1.0 / math.sqrt(hidden)

        def uniform(*shape: int) -> nn.Parameter:
            w = [torch.rand(*shape, generator=g) for g in generators]
            return nn.Parameter((torch.stack(w) * 2 - 1) * bound)

        # Gates in PyTorch's order: reset, update, new.
        self.w_ih, self.w_hh = uniform(embed, 3 * hidden), uniform(hidden, 3 * hidden)
        self.b_ih, self.b_hh = uniform(1, 3 * hidden), uniform(1, 3 * hidden)

    def step(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One step: input ``(n, B, d)``, state ``(n, B, H)`` -> the next state."""
        gi = torch.baddbmm(self.b_ih, torch.relu(self.embed(x)), self.w_ih)
        return _gru_cell(gi, h, self.w_hh, self.b_hh)

    def zeros(self, n_batch: int, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.zeros(self.w_hh.shape[0], n_batch, self.hidden, device=device)


def _gru_cell(
    gi: torch.Tensor, h: torch.Tensor, w_hh: torch.Tensor, b_hh: torch.Tensor
) -> torch.Tensor:
    gh = torch.baddbmm(b_hh, h, w_hh)
    k = h.shape[-1]
    rz = torch.sigmoid(gi[..., : 2 * k] + gh[..., : 2 * k])
    r, z = rz[..., :k], rz[..., k:]
    new = torch.tanh(gi[..., 2 * k :] + r * gh[..., 2 * k :])
    return new + z * (h - new)  # (1 - z) * new + z * h


def encode(encoders: Sequence[StackedGRU], x: torch.Tensor) -> list[torch.Tensor]:
    """Every encoder's summaries ``h_0..h_{T-1}`` of the sequences ``x`` ``(n, B, T, d)``,
    each from a zero state at ``x``'s first step; returns one ``(n, B, T, H)`` each.

    The encoders (each of ``n`` seeds) run as one stack of ``len(encoders) * n``: their
    parameters are concatenated once, so a step costs one matmul for all of them.
    Gradients reach each encoder's own parameters through the concatenation.
    """
    k, (n, b, t, d) = len(encoders), x.shape
    cat = [
        torch.cat([getattr(e, name) for e in encoders]) for name in ("w_ih", "w_hh", "b_ih", "b_hh")
    ]
    w_ih, w_hh, b_ih, b_hh = cat
    embed_w = torch.cat([e.embed.weight for e in encoders])
    embed_b = torch.cat([e.embed.bias for e in encoders])
    xs = x.repeat(k, 1, 1, 1).reshape(k * n, b * t, d)
    # The input side of every step at once: (k n, B T, 3H) -> (T, k n, B, 3H).
    gi = torch.baddbmm(b_ih, torch.relu(torch.baddbmm(embed_b, xs, embed_w)), w_ih)
    gi = gi.reshape(k * n, b, t, -1).permute(2, 0, 1, 3)
    h = torch.zeros(k * n, b, encoders[0].hidden, device=x.device, dtype=gi.dtype)
    out = []
    for g in gi.unbind(0):  # one backward node for all steps (indexing makes one a step)
        h = _gru_cell(g, h, w_hh, b_hh)
        out.append(h)
    hs = torch.stack(out, dim=2)  # (k n, B, T, H)
    return list(hs.split(n))


class RecurrentActor(nn.Module):
    """The actor of ``n`` seeds: its own encoder, then SAC's squashed-Gaussian head."""

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        obs_dim: int,
        act_dim: int,
        net_arch: Sequence[int],
        residual_blocks: int = 0,
    ):
        super().__init__()
        self.encoder = StackedGRU(generators, input_dim(obs_dim, act_dim))
        self.head = Actor(generators, self.encoder.hidden, act_dim, net_arch, residual_blocks)


class RecurrentCritic(nn.Module):
    """The critic of ``n`` seeds: its own encoder, then two Q heads on ``(h_i, a_i)``."""

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        obs_dim: int,
        act_dim: int,
        net_arch: Sequence[int],
        residual_blocks: int = 0,
    ):
        super().__init__()
        self.encoder = StackedGRU(generators, input_dim(obs_dim, act_dim))
        self.heads = TwinCritic(generators, self.encoder.hidden, act_dim, net_arch, residual_blocks)
