"""The T-REX baseline potential: a learned state reward ``r(s)`` (Brown et al., 2019).

A reward network is trained to rank trajectory snippets: for a pair of
snippets from two episodes with different returns (undiscounted sums of the
normalised rewards, an affine map of the raw ones, so the ranking is the
same), the Bradley-Terry model ``P(better) = softmax(sum r over each snippet)``
is fit by cross-entropy. The potential is ``r(s)`` itself.

Snippets (the usual T-REX sampling, generalised to episodes of any length):
each snippet is ``snippet_length`` steps, or the whole episode when shorter
(padded and masked); the worse episode's snippet starts at a uniform step
``t_w`` among those both episodes allow, the better one's at a uniform step
``t_b >= t_w``. Starting the better snippet no earlier in the episode keeps
the ranking from being learnt from "later states look worse" artefacts and
matches the T-REX code's progress prior.

Episodes are split once into training and held-out ones; each epoch draws
fresh training pairs from the trainer's generator, and reports the accuracy
on a fixed set of held-out snippet pairs (``val_acc``) and on all pairs of
whole held-out episodes (``val_episode_acc``, summed ``r`` against the true
return). The state with the lowest held-out loss is kept.

With ``standardise`` (default) the exported ``r`` is shifted and scaled to
mean 0, std 1 over the data's states (folded into the last layer), so
``beta = 1`` shapes on the scale of the normalised rewards.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from confounded_envs.errors import UserError
from potentials.hyperparams import check_config
from potentials.nets import HeadsMLP
from potentials.normalisation import OfflineArrays, RewardScale
from potentials.training import FitOutput, Phase, Trainer

__all__ = ["TREXConfig", "Episodes", "fit_trex", "sample_pairs", "standardised"]


@dataclass
class TREXConfig:
    """T-REX hyperparameters (Brown et al.: 50-step snippets, Adam at 1e-4)."""

    epochs: int = 50
    """epochs; each draws n_pairs fresh snippet pairs"""
    n_pairs: int = 5000
    """training snippet pairs per epoch"""
    snippet_length: int = 50
    """steps per snippet (whole episode when shorter)"""
    batch_pairs: int = 64
    """snippet pairs per gradient step"""
    lr: float = 1e-4
    """Adam learning rate"""
    weight_decay: float = 1e-4
    """Adam weight decay (keeps r bounded: the ranking loss only sees differences)"""
    hidden: int = 256
    """width of every hidden layer"""
    layers: int = 2
    """hidden layers of the reward network"""
    val_fraction: float = 0.1
    """share of episodes held out for the ranking accuracy and model selection"""
    n_val_pairs: int = 1000
    """fixed held-out snippet pairs"""
    standardise: bool = True
    """export (r - mean) / std over the data's states, so beta=1 is on the reward scale"""
    seed: int = 0
    """seed of every random draw"""

    RANGES: ClassVar[dict[str, str]] = {
        **dict.fromkeys(
            ["epochs", "n_pairs", "snippet_length", "batch_pairs", "hidden", "layers"],
            "positive_int",
        ),
        "n_val_pairs": "positive_int",
        "lr": "positive",
        "weight_decay": "nonnegative",
        "val_fraction": "fraction",
        "seed": "nonnegative_int",
    }
    """the range of each numeric field (:mod:`potentials.hyperparams`)"""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass
class Episodes:
    """Where each episode lies in the arrays: first row, length and return, ``(E,)`` each."""

    start: torch.Tensor
    length: torch.Tensor
    ret: torch.Tensor

    @classmethod
    def from_arrays(cls, episode: np.ndarray, y: np.ndarray) -> Episodes:
        """Episodes from the (contiguous) ``episode`` ids and their rewards ``y``."""
        episode = np.asarray(episode)
        start = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
        length = np.diff(np.r_[start, len(episode)])
        ret = np.add.reduceat(np.asarray(y, dtype=np.float64), start)
        return cls(torch.as_tensor(start), torch.as_tensor(length), torch.as_tensor(ret))

    def subset(self, idx: torch.Tensor) -> Episodes:
        return Episodes(self.start[idx], self.length[idx], self.ret[idx])

    def __len__(self) -> int:
        return len(self.start)

    def ranked(self) -> bool:
        """Whether any two episodes differ in return (else there is nothing to rank)."""
        return len(self) > 1 and bool((self.ret != self.ret[0]).any())


def _uniform_int(high: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """One uniform integer in ``[0, high]`` per entry (``high >= 0``), from ``gen``."""
    u = torch.rand(high.shape, generator=gen, dtype=torch.float64)
    return torch.minimum((u * (high + 1)).long(), high)


def sample_pairs(eps: Episodes, n: int, snippet_length: int, gen: torch.Generator):
    """``n`` snippet pairs ``(rows (n, 2, L), mask (n, 2, L))``, index 0 the worse episode.

    Row indices of padded steps repeat the snippet's first row (masked out).
    """
    if not eps.ranked():
        raise UserError("T-REX needs episodes with different returns to rank")
    i, j = _distinct_pairs(eps.ret, n, gen)
    swap = eps.ret[i] > eps.ret[j]
    worse, better = torch.where(swap, j, i), torch.where(swap, i, j)
    lw = eps.length[worse].clamp(max=snippet_length)
    lb = eps.length[better].clamp(max=snippet_length)
    last_w, last_b = eps.length[worse] - lw, eps.length[better] - lb
    t_w = _uniform_int(torch.minimum(last_w, last_b), gen)
    t_b = t_w + _uniform_int(last_b - t_w, gen)  # the better snippet starts no earlier
    steps = torch.arange(snippet_length)
    first = torch.stack([eps.start[worse] + t_w, eps.start[better] + t_b], 1)  # (n, 2)
    mask = steps < torch.stack([lw, lb], 1)[..., None]  # (n, 2, L)
    rows = torch.where(mask, first[..., None] + steps, first[..., None])
    return rows, mask


def _distinct_pairs(ret: torch.Tensor, n: int, gen: torch.Generator):
    """``n`` uniform episode pairs ``(i, j)`` with different returns (by rejection)."""
    out_i, out_j, got = [], [], 0
    while got < n:
        cand = torch.randint(len(ret), (2, 2 * n), generator=gen)
        keep = ret[cand[0]] != ret[cand[1]]
        out_i.append(cand[0][keep])
        out_j.append(cand[1][keep])
        got += int(keep.sum())
    return torch.cat(out_i)[:n], torch.cat(out_j)[:n]


def _snippet_returns(net: HeadsMLP, s: torch.Tensor, rows, mask) -> torch.Tensor:
    """``(P, 2)`` predicted returns of the snippets: masked sums of ``r``."""
    r = net(s[rows.reshape(-1)])[0].reshape(rows.shape)
    return (r * mask).sum(-1)


def _bt_loss(pred: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bradley-Terry cross-entropy with label "index 1 is better", and the accuracy."""
    margin = pred[:, 1] - pred[:, 0]
    return torch.nn.functional.softplus(-margin).mean(), (margin > 0).float().mean()


@torch.no_grad()
def _rewards(net: HeadsMLP, s: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
    return torch.cat([net(s[i : i + chunk])[0] for i in range(0, len(s), chunk)])


@torch.no_grad()
def _episode_accuracy(net: HeadsMLP, s: torch.Tensor, eps: Episodes) -> float:
    """Share of held-out episode pairs (different returns) ordered right by summed ``r``."""
    rows = torch.cat(
        [torch.arange(int(a), int(a + n)) for a, n in zip(eps.start, eps.length, strict=True)]
    )
    ep_of_row = torch.repeat_interleave(torch.arange(len(eps)), eps.length)
    pred = torch.zeros(len(eps), dtype=torch.float64).index_add_(
        0, ep_of_row, _rewards(net, s[rows]).double()
    )
    true_diff = eps.ret[:, None] - eps.ret[None, :]
    pred_diff = pred[:, None] - pred[None, :]
    valid = true_diff > 0
    return float((pred_diff[valid] > 0).double().mean()) if valid.any() else float("nan")


def _split(eps: Episodes, cfg: TREXConfig) -> tuple[Episodes, Episodes]:
    """Training and held-out episodes; held-out = training when too few to split."""
    perm = torch.randperm(len(eps), generator=torch.Generator().manual_seed(cfg.seed + 1))
    n_val = int(round(cfg.val_fraction * len(eps)))
    val, train = eps.subset(perm[:n_val]), eps.subset(perm[n_val:])
    if n_val < 2 or not val.ranked() or not train.ranked():
        # NOTE: with very few episodes the "held-out" metrics measure the training fit.
        return eps, eps
    return train, val


def standardised(net: HeadsMLP, mean: float, std: float) -> HeadsMLP:
    """A copy of ``net`` whose output is ``(r - mean) / std`` (folded into the last layer)."""
    out = copy.deepcopy(net)
    with torch.no_grad():
        out.weights[-1].div_(std)
        out.biases[-1].sub_(mean).div_(std)
    return out


def fit_trex(
    arrays: OfflineArrays,
    cfg: TREXConfig,
    run_dir: str | Path,
    progress: bool = True,
    reward_scale: RewardScale | None = None,
) -> FitOutput:
    """Fit ``r(s)`` by snippet ranking; the potential is ``r`` (standardised by default).

    ``reward_scale`` is accepted as every fit's is (``potentials.fit`` passes it) and
    unused: the ranking loss has no rule in reward units.

    Runs on the CPU whatever the default device: the fit is small (minutes) and every
    draw comes from the trainer's CPU generator.
    """
    with torch.device("cpu"):
        return _fit(arrays, cfg, run_dir, progress)


def _fit(arrays: OfflineArrays, cfg: TREXConfig, run_dir: str | Path, progress: bool) -> FitOutput:
    s = torch.as_tensor(np.asarray(arrays.s, dtype=np.float32))
    train, val = _split(Episodes.from_arrays(arrays.episode, arrays.y), cfg)
    trainer = Trainer.for_fit(run_dir, cfg, arrays, progress, "epochs")
    torch.manual_seed(cfg.seed + 3)  # network init
    net = HeadsMLP(s.shape[1], 1, cfg.hidden, cfg.layers)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val_gen = torch.Generator().manual_seed(cfg.seed + 2)  # fixed held-out pairs
    val_rows, val_mask = sample_pairs(val, cfg.n_val_pairs, cfg.snippet_length, val_gen)

    def epoch(_: int) -> dict[str, float]:
        rows, mask = sample_pairs(train, cfg.n_pairs, cfg.snippet_length, trainer.generator)
        tot_loss = tot_acc = 0.0
        batches = torch.arange(cfg.n_pairs).split(cfg.batch_pairs)
        for b in batches:
            loss, acc = _bt_loss(_snippet_returns(net, s, rows[b], mask[b]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot_loss, tot_acc = tot_loss + loss.item(), tot_acc + acc.item()
        with torch.no_grad():
            v_loss, v_acc = _bt_loss(_snippet_returns(net, s, val_rows, val_mask))
        return {
            "loss": tot_loss / len(batches),
            "acc": tot_acc / len(batches),
            "val_loss": v_loss.item(),
            "val_acc": v_acc.item(),
            "val_episode_acc": _episode_accuracy(net, s, val),
        }

    phase = Phase("trex", cfg.epochs, {"r": net}, {"r": opt}, epoch, select={"r": "val_loss"})
    history = trainer.run(phase)
    r = _rewards(net, s)
    mean, std = (float(r.mean()), float(r.std().clamp(min=1e-8))) if cfg.standardise else (0.0, 1.0)
    exported = standardised(net, mean, std)
    return FitOutput(
        tensors=exported.export(["r0"]),
        network={"heads": ["r0"], "reduce": "mean"},
        history={"trex": history},
        extras={"reward": net, "potential": exported, "r_mean": mean, "r_std": std},
    )
