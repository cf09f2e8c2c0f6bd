"""The batched engine's update against a plain SAC written here, seed independence, the buffer."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from torch import nn

from confounded_envs.benchmark.engines.batched.buffer import FIELDS, ReplayBuffer
from confounded_envs.benchmark.engines.batched.precision import resolve_precision
from confounded_envs.benchmark.engines.batched.sac import BatchedSAC, SACHyper

OBS, ACT, B = 5, 2, 16
HYPER = SACHyper(net_arch=(16, 16), policy_frequency=2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _batch(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randn(n, B, OBS, generator=g),
        "action": torch.rand(n, B, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(n, B, generator=g),
        "next_obs": torch.randn(n, B, OBS, generator=g),
        "terminated": (torch.rand(n, B, generator=g) < 0.2).float(),
    }


def _mlp(layers, i: int, prefix: str = "") -> nn.Sequential:
    """A plain nn.Sequential with slot ``i`` of stacked layers (weights (in, out))."""
    mods: list[nn.Module] = []
    for k, layer in enumerate(layers):
        lin = nn.Linear(*layer.weight.shape[-2:])
        with torch.no_grad():
            lin.weight.copy_(layer.weight[i].reshape(layer.weight.shape[-2:]).T)
            lin.bias.copy_(layer.bias[i].reshape(-1))
        mods.append(lin)
        if k < len(layers) - 1:
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


class PlainSAC:
    """Single-seed SAC as in SB3 (fixed alpha), with TD3's actor delay: the reference."""

    def __init__(self, sac: BatchedSAC, i: int):
        h = self.h = sac.hyper
        self.actor = _mlp([*sac.actor.net.hidden, sac.actor.net.output], i)
        self.q = [self._q(sac.critic, i, j) for j in range(2)]
        self.q_t = [copy.deepcopy(q).requires_grad_(False) for q in self.q]
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=h.policy_lr)
        self.opt_q = torch.optim.Adam([p for q in self.q for p in q.parameters()], lr=h.q_lr)
        self.g = torch.Generator()
        self.g.set_state(sac.generators[i].get_state())
        self.updates = 0

    @staticmethod
    def _q(critic, i: int, j: int) -> nn.Sequential:
        layers = [*critic.net.hidden, critic.net.output]

        class View:  # slot j of seed i's (2, ...) parameters
            def __init__(self, layer):
                self.weight, self.bias = layer.weight[:, j], layer.bias[:, j]

        return _mlp([View(layer) for layer in layers], i)

    def sample(self, obs):
        out = self.actor(obs)
        mean, log_std = out[:, :ACT], out[:, ACT:].clamp(-20, 2)
        std = log_std.exp()
        eps = torch.randn(obs.shape[0], ACT, generator=self.g)
        u = mean + std * eps
        a = torch.tanh(u)
        logp = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
        return a, logp - torch.log(1 - a**2 + 1e-6).sum(-1)

    def update(self, b):
        h = self.h
        with torch.no_grad():
            a2, logp2 = self.sample(b["next_obs"])
            x2 = torch.cat([b["next_obs"], a2], -1)
            q2 = torch.min(*(q(x2).squeeze(-1) for q in self.q_t))
            y = b["reward"] + h.gamma * (1 - b["terminated"]) * (q2 - h.alpha * logp2)
        x = torch.cat([b["obs"], b["action"]], -1)
        loss_q = 0.5 * sum(nn.functional.mse_loss(q(x).squeeze(-1), y) for q in self.q)
        self.opt_q.zero_grad()
        loss_q.backward()
        self.opt_q.step()
        if self.updates % h.policy_frequency == 0:
            a, logp = self.sample(b["obs"])
            xa = torch.cat([b["obs"], a], -1)
            qa = torch.min(*(q(xa).squeeze(-1) for q in self.q))
            loss_a = (h.alpha * logp - qa).mean()
            self.opt_a.zero_grad()
            loss_a.backward()
            self.opt_a.step()
        with torch.no_grad():
            for q, qt in zip(self.q, self.q_t, strict=True):
                for p, pt in zip(q.parameters(), qt.parameters(), strict=True):
                    pt.mul_(1 - h.tau).add_(p, alpha=h.tau)
        self.updates += 1
        return loss_q.item()


def _slot(sac: BatchedSAC, i: int) -> dict[str, torch.Tensor]:
    nets = {"actor": sac.actor, "critic": sac.critic, "target": sac.critic_target}
    return {f"{k}.{n}": p.detach()[i].clone() for k, net in nets.items()
            for n, p in net.named_parameters()}  # fmt: skip


def test_update_matches_a_plain_single_seed_sac():
    sac = BatchedSAC(OBS, ACT, [11, 12, 13], HYPER)
    ref = PlainSAC(sac, 1)
    for k in range(5):  # updates 0, 2, 4 train the actor; 1, 3 do not
        batch = _batch(3, seed=k)
        losses = sac.update(batch)
        ref_loss = ref.update({f: v[1] for f, v in batch.items()})
        assert float(losses["critic_loss"][1]) == pytest.approx(ref_loss, rel=1e-5, abs=1e-6)
        assert ("actor_loss" in losses) == (k % 2 == 0)
    want_actor = _mlp([*sac.actor.net.hidden, sac.actor.net.output], 1)
    for (name, p), q in zip(ref.actor.named_parameters(), want_actor.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6, msg=name)
    for j in range(2):
        for p, q in zip(ref.q_t[j].parameters(), PlainSAC._q(sac.critic_target, 1, j).parameters(),
                        strict=True):  # fmt: skip
            torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


def test_delayed_actor_stays_put_between_its_updates():
    sac = BatchedSAC(OBS, ACT, [0], SACHyper(net_arch=(8,), policy_frequency=3))
    snapshots = []
    for k in range(4):
        sac.update(_batch(1, seed=k))
        snapshots.append(sac.actor.net.output.weight.detach().clone())
    assert not torch.equal(snapshots[0], sac.actor.net.output.weight)  # moved at update 3
    assert torch.equal(snapshots[0], snapshots[1]) and torch.equal(snapshots[1], snapshots[2])


def test_seed_alone_and_among_five_learn_identically():
    alone = BatchedSAC(OBS, ACT, [3], HYPER)
    among = BatchedSAC(OBS, ACT, [0, 1, 3, 7, 9], HYPER)
    for k in range(4):
        batch5 = _batch(5, seed=k)
        among.update(batch5)
        alone.update({f: v[2:3] for f, v in batch5.items()})
        obs = batch5["obs"][:, :1]
        assert torch.equal(among.act(obs)[2], alone.act(obs[2:3])[0])
    a, b = _slot(alone, 0), _slot(among, 2)
    for name in a:
        assert torch.equal(a[name], b[name]), name


def test_residual_blocks_are_part_of_the_nets():
    plain = BatchedSAC(OBS, ACT, [0], SACHyper(net_arch=(16,)))
    res = BatchedSAC(OBS, ACT, [0], SACHyper(net_arch=(16,), residual_blocks=2))
    n_plain = sum(p[0].numel() for p in plain.actor.parameters())
    n_res = sum(p[0].numel() for p in res.actor.parameters())
    assert n_res - n_plain == 2 * 2 * (16 * 16 + 16)  # two blocks of two 16x16 layers
    before = {k: v.clone() for k, v in res.critic.state_dict().items()}
    losses = res.update(_batch(1))
    assert torch.isfinite(losses["critic_loss"]).all()
    moved = {k for k, v in res.critic.state_dict().items() if not torch.equal(v, before[k])}
    assert {k for k in before if "blocks" in k} <= moved  # the blocks get gradient steps
    # With the blocks' second layers zeroed, each block adds 0: h <- h + 0, and the net is
    # relu(input layer) then the output layer, i.e. a plain net of one hidden layer.
    for block in res.actor.net.blocks_b:
        torch.nn.init.zeros_(block.weight)
        torch.nn.init.zeros_(block.bias)
    obs = torch.randn(1, 7, OBS)
    mlp = res.actor.net
    h = torch.relu(mlp.input(obs))
    torch.testing.assert_close(res.actor.net(obs), mlp.output(torch.relu(h)))


def test_bf16_falls_back_without_native_support(capsys):
    assert resolve_precision("bf16", torch.device("cpu"), has_bf16=False) == "fp32"
    assert "runs in fp32" in capsys.readouterr().err
    assert resolve_precision("bf16", torch.device("cpu"), has_bf16=True) == "bf16"
    assert resolve_precision("fp32", torch.device("cpu"), has_bf16=True) == "fp32"


def test_bf16_keeps_fp32_master_weights_and_losses():
    sac = BatchedSAC(OBS, ACT, [0, 1], HYPER, precision="bf16")
    losses = sac.update(_batch(2))
    assert all(p.dtype == torch.float32 for p in sac.critic.parameters())
    assert losses["critic_loss"].dtype == torch.float32
    assert torch.isfinite(losses["critic_loss"]).all()
    # The matmuls did run in bf16: the same seeds and batch in fp32 give a loss close to
    # it, but not the same.
    fp32 = BatchedSAC(OBS, ACT, [0, 1], HYPER).update(_batch(2))["critic_loss"]
    torch.testing.assert_close(losses["critic_loss"], fp32, rtol=5e-2, atol=1e-3)
    assert not torch.equal(losses["critic_loss"], fp32)


# -- the buffer ------------------------------------------------------------------------
def _fill(buf: ReplayBuffer, n: int, start: int = 0) -> None:
    for k in range(start, start + n):
        buf.add(np.full(3, k), np.full(2, -k), float(k), np.full(3, k + 1), k % 7 == 0)


def test_buffer_grows_on_demand_and_overwrites_oldest_when_full():
    buf = ReplayBuffer(3, 2, capacity=3000, rng=np.random.default_rng(0))
    _fill(buf, 1500)
    assert len(buf) == 1500 and len(buf._data["reward"]) == 2048  # doubled once from 1024
    _fill(buf, 2000, start=1500)
    assert len(buf) == 3000 and buf.added == 3500
    rewards = set(buf._data["reward"].astype(int))
    assert rewards == set(range(500, 3500))  # the 500 oldest are gone


@pytest.mark.parametrize("capacity", [50, 4096])
def test_buffer_round_trips_through_chunks(capacity):
    buf = ReplayBuffer(3, 2, capacity=capacity, rng=np.random.default_rng(0))
    copy_ = ReplayBuffer(3, 2, capacity=capacity, rng=np.random.default_rng(0))
    marks = [0]
    for n in (30, 45, 10):  # chunks between "snapshots"; the second one wraps at 50
        _fill(buf, n, start=marks[-1])
        keep = max(0, buf.added - capacity)
        start = max(marks[-1], keep)
        if copy_.added < start:
            copy_.added = start  # older chunks were pruned
        copy_.add_chunk(buf.chunk(start))
        marks.append(buf.added)
    assert copy_.added == buf.added == 85
    for f in FIELDS:
        np.testing.assert_array_equal(copy_._data[f][: len(buf)], buf._data[f][: len(buf)])
    assert buf.sample_indices(8).max() < len(buf)


def test_buffer_refuses_a_chunk_of_other_sizes():
    buf = ReplayBuffer(3, 2, capacity=10, rng=np.random.default_rng(0))
    bad = {f: np.zeros((4, 5)) if f == "obs" else np.zeros((4, 3) if "obs" in f else (4,))
           for f in FIELDS}  # fmt: skip
    with pytest.raises(ValueError, match="obs"):
        buf.add_chunk(bad)


def test_log_prob_is_sb3s_squashed_gaussian():
    sac = BatchedSAC(OBS, ACT, [0], HYPER)
    obs = torch.randn(1, 4, OBS)
    noise = torch.zeros(1, 4, ACT)
    a, logp = sac.actor.sample(obs, noise)
    mean, log_std = sac.actor(obs)
    want = -log_std - 0.5 * math.log(2 * math.pi) - torch.log(1 - torch.tanh(mean) ** 2 + 1e-6)
    torch.testing.assert_close(logp, want.sum(-1))
    torch.testing.assert_close(a, torch.tanh(mean))
