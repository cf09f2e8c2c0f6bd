"""The batched engine's networks: N seeds' MLPs stacked, one ``torch.baddbmm`` per layer.

Every parameter has the seed on dimension 0, so seed ``i``'s network is the slice ``[i]``
of each tensor and nothing else. Each seed's slice is initialised from its own
generator with PyTorch's ``nn.Linear`` default (weights and biases uniform in
``+-1/sqrt(fan_in)``, as SB3's SAC nets get), so a seed's network does not depend on
which seeds share the stack.

Two trunks (``net_arch`` widths; ``residual_blocks``):

- plain (``residual_blocks=0``, the default, SB3's ``MlpPolicy``): Linear, ReLU per
  hidden width, then the output layer;
- residual (``residual_blocks=K``, the paper's table lists 2): ``Linear(in, w)``, ReLU,
  then K blocks ``h <- h + W_b relu(W_a h + a) + b`` (two ``w x w`` layers each), a ReLU,
  then the output layer; ``w`` is the single width of ``net_arch``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["LOG_STD_MIN", "LOG_STD_MAX", "StackedLinear", "StackedMLP", "Actor", "TwinCritic"]

# SB3's clamp of the actor's log std.
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class StackedLinear(nn.Module):
    """``n`` independent linear layers: ``x (n, B, fan_in) -> (n, B, fan_out)``."""

    def __init__(self, generators: Sequence[torch.Generator], fan_in: int, fan_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(fan_in)
        w = [torch.rand(fan_in, fan_out, generator=g) for g in generators]
        b = [torch.rand(1, fan_out, generator=g) for g in generators]
        self.weight = nn.Parameter((torch.stack(w) * 2 - 1) * bound)
        self.bias = nn.Parameter((torch.stack(b) * 2 - 1) * bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Leading dims folded into one: the critic keeps its parameters as (n, 2, ...).
        return torch.baddbmm(self.bias.flatten(0, -3), x, self.weight.flatten(0, -3))


class StackedMLP(nn.Module):
    """``n`` independent MLPs ``fan_in -> net_arch -> fan_out`` (see the module doc)."""

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        fan_in: int,
        fan_out: int,
        net_arch: Sequence[int],
        residual_blocks: int = 0,
    ):
        super().__init__()
        self.residual_blocks = residual_blocks
        if residual_blocks:
            w = net_arch[0]
            self.input = StackedLinear(generators, fan_in, w)
            # Block k is (blocks_a[k], blocks_b[k]); drawn in that order from each stream.
            self.blocks_a, self.blocks_b = nn.ModuleList(), nn.ModuleList()
            for _ in range(residual_blocks):
                self.blocks_a.append(StackedLinear(generators, w, w))
                self.blocks_b.append(StackedLinear(generators, w, w))
            self.output = StackedLinear(generators, w, fan_out)
        else:
            sizes = [fan_in, *net_arch]
            self.hidden = nn.ModuleList(
                StackedLinear(generators, a, b) for a, b in zip(sizes, sizes[1:], strict=False)
            )
            self.output = StackedLinear(generators, sizes[-1], fan_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.residual_blocks:
            h = torch.relu(self.input(x))
            for layer_a, layer_b in zip(self.blocks_a, self.blocks_b, strict=True):
                h = h + layer_b(torch.relu(layer_a(h)))
            return self.output(torch.relu(h))
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return self.output(x)


class Actor(nn.Module):
    """SB3's squashed-Gaussian SAC actor for ``n`` seeds; actions in ``[-1, 1]``.

    One output layer gives the mean and the log std (SB3 has two ``Linear`` heads on the
    same features: the same function and the same initial distribution).
    """

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        obs_dim: int,
        act_dim: int,
        net_arch: Sequence[int],
        residual_blocks: int = 0,
    ):
        super().__init__()
        self.act_dim = act_dim
        self.net = StackedMLP(generators, obs_dim, 2 * act_dim, net_arch, residual_blocks)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std, in fp32, each ``(n, B, act_dim)``."""
        out = self.net(obs).float()
        mean, log_std = out[..., : self.act_dim], out[..., self.act_dim :]
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action ``tanh(mean + std * noise)`` and its log-probability.

        The log-probability is SB3's: the Gaussian's, minus ``sum log(1 - a^2 + 1e-6)``.
        """
        mean, log_std = self(obs)
        u = mean + log_std.exp() * noise
        action = torch.tanh(u)
        gauss = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = (gauss - torch.log(1 - action.pow(2) + 1e-6)).sum(-1)
        return action, log_prob

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(obs)[0])


class TwinCritic(nn.Module):
    """SAC's two Q networks for each of ``n`` seeds, as one stack of ``2n`` MLPs.

    Parameters have shape ``(n, 2, ...)`` (seed first, then Q1/Q2), so a seed's slice is
    ``[i]`` as everywhere in the engine; each layer folds them into ``2n`` matrices.
    """

    def __init__(
        self,
        generators: Sequence[torch.Generator],
        obs_dim: int,
        act_dim: int,
        net_arch: Sequence[int],
        residual_blocks: int = 0,
    ):
        super().__init__()
        twice = [g for g in generators for _ in range(2)]  # Q1 then Q2 from each seed's stream
        self.n = len(generators)
        self.net = StackedMLP(twice, obs_dim + act_dim, 1, net_arch, residual_blocks)
        for p in self.net.parameters():  # (2n, ...) -> (n, 2, ...)
            p.data = p.data.reshape(self.n, 2, *p.shape[1:])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q1 and Q2 of every seed, fp32, ``(n, 2, B)``."""
        x = torch.cat([obs, action.to(obs.dtype)], dim=-1)
        n, b, d = x.shape
        x = x.unsqueeze(1).expand(n, 2, b, d).reshape(2 * n, b, d)
        return self.net(x).float().reshape(n, 2, b)
