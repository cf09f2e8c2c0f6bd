"""The recurrent engine's parts: the GRU, the segment buffer, the masked losses."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from confounded_envs.benchmark.engines.batched.sac import SACHyper, seed_generator
from confounded_envs.benchmark.engines.recurrent.buffer import SequenceBuffer
from confounded_envs.benchmark.engines.recurrent.nets import StackedGRU, encode
from confounded_envs.benchmark.engines.recurrent.sac import RecurrentSAC, encoder_inputs

OBS, ACT = 3, 2
HYPER = SACHyper(net_arch=(16, 16), policy_frequency=1)


def _gens(*seeds: int) -> list[torch.Generator]:
    return [seed_generator(s) for s in seeds]


def test_gru_step_is_torchs_gru_cell():
    gru = StackedGRU(_gens(0), in_dim=4, embed=5, hidden=6)
    cell = torch.nn.GRUCell(5, 6)
    with torch.no_grad():
        cell.weight_ih.copy_(gru.w_ih[0].T)
        cell.weight_hh.copy_(gru.w_hh[0].T)
        cell.bias_ih.copy_(gru.b_ih[0, 0])
        cell.bias_hh.copy_(gru.b_hh[0, 0])
    x, h = torch.randn(1, 7, 4), torch.randn(1, 7, 6)
    embedded = torch.relu(gru.embed(x))
    torch.testing.assert_close(gru.step(x, h)[0], cell(embedded[0], h[0]))


def test_encode_over_a_sequence_equals_stepping_from_zero():
    """Training (a whole segment at once) and acting (a step at a time) agree."""
    encoders = [StackedGRU(_gens(0, 1), in_dim=4, embed=5, hidden=6) for _ in range(2)]
    x = torch.randn(2, 3, 9, 4)
    outs = encode(encoders, x)
    for enc, out in zip(encoders, outs, strict=True):
        h = enc.zeros(3)
        for t in range(9):
            h = enc.step(x[:, :, t], h)
            torch.testing.assert_close(out[:, :, t], h)


def test_a_seeds_encoder_does_not_depend_on_its_neighbours():
    alone = StackedGRU(_gens(5), in_dim=4)
    among = StackedGRU(_gens(2, 5, 9), in_dim=4)
    for a, b in zip(alone.parameters(), among.parameters(), strict=True):
        assert torch.equal(a[0], b[1])


def _buffer(episodes: list[int], capacity: int = 100, seed: int = 0) -> SequenceBuffer:
    """A buffer holding episodes of the given lengths; obs = the transition's number."""
    buf = SequenceBuffer(OBS, ACT, capacity, np.random.default_rng(seed))
    k = 0
    for e, length in enumerate(episodes):
        prev_a, prev_r = np.zeros(ACT, np.float32), 0.0
        for i in range(length):
            a = np.full(ACT, 0.1 * k, np.float32)
            buf.add_step(np.full(OBS, k, np.float32), a, float(k), np.full(OBS, k + 1, np.float32),
                         i == length - 1, prev_a, prev_r, e)  # fmt: skip
            prev_a, prev_r = a, float(k)
            k += 1
    return buf


def test_segments_never_cross_an_episode_boundary_and_padding_is_zero_and_masked():
    buf = _buffer([5, 3, 8])
    episode_of = np.repeat([0, 1, 2], [5, 3, 8])
    data, mask = buf.sample_segments(200, 6)
    assert mask[:, 0].all()
    assert (np.diff(mask.astype(int), axis=1) <= 0).all()  # the valid slots are a prefix
    starts = data["obs"][:, 0, 0].astype(int)
    for row, start in enumerate(starts):
        n = mask[row].sum()
        # Valid up to the episode's end (or 6), consecutive transitions, all one episode.
        end = np.flatnonzero(episode_of == episode_of[start]).max() + 1
        assert n == min(6, end - start)
        assert (data["obs"][row, :n, 0] == np.arange(start, start + n)).all()
        assert (data["episode"][row, :n] == episode_of[start]).all()
        for k, v in data.items():
            assert not v[row, n:].any(), k


def test_segments_stop_at_the_newest_transition_and_at_overwritten_slots():
    buf = _buffer([30], capacity=10)  # one episode overwrote itself thrice
    data, mask = buf.sample_segments(100, 10)
    obs = data["obs"][:, :, 0]
    assert obs[:, 0].min() >= 20  # only the newest 10 are stored
    for row in range(100):
        n = mask[row].sum()
        assert obs[row, n - 1] == 29 or n == 10  # cut by the newest transition
    ring = _buffer([6, 6], capacity=10)  # the 2nd episode overwrote the 1st's first two
    data, mask = ring.sample_segments(200, 10)
    first = data["episode"][:, 0] == 0
    assert (mask[first].sum(1) <= 4).all()  # episode 0 keeps transitions 2..5 only


def test_segments_of_a_growing_buffer_stop_at_its_newest_transition():
    """The arrays grow on demand (1024 first): a segment may not index past them."""
    buf = _buffer([1024], capacity=10_000)
    data, mask = buf.sample_segments(500, 8)
    last = data["obs"][:, :, 0].max(axis=1)
    assert last.max() == 1023 and (mask.sum(1) == np.minimum(8, 1024 - data["obs"][:, 0, 0])).all()


def _batch(buf: SequenceBuffer, n: int, b: int, length: int) -> tuple[dict, torch.Tensor]:
    parts = [buf.sample_segments(b, length) for _ in range(n)]
    fields = [k for k in parts[0][0] if k != "episode"]
    batch = {k: torch.from_numpy(np.stack([p[0][k] for p in parts])) for k in fields}
    return batch, torch.from_numpy(np.stack([p[1] for p in parts]))


def _losses(sac: RecurrentSAC, batch: dict, mask: torch.Tensor) -> dict[str, torch.Tensor]:
    return copy.deepcopy(sac).update({k: v.clone() for k, v in batch.items()}, mask)


def test_padding_changes_no_loss():
    sac = RecurrentSAC(OBS, ACT, [0, 1], HYPER)
    batch, mask = _batch(_buffer([4, 9, 3]), 2, 8, 6)
    assert not mask.all()  # some segments are padded
    garbage = {k: torch.where(_expand(mask, v), v, torch.randn_like(v) * 100)
               for k, v in batch.items()}  # fmt: skip
    clean, dirty = _losses(sac, batch, mask), _losses(sac, garbage, mask)
    for k in ("critic_loss", "actor_loss"):
        torch.testing.assert_close(clean[k], dirty[k], rtol=0, atol=0)


def _expand(mask: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return mask.reshape(*mask.shape, *([1] * (v.dim() - 3)))


def test_an_earlier_episode_changes_no_loss_of_a_later_one():
    """Segments of the 2nd episode read nothing of the 1st, however it is perturbed."""
    sac = RecurrentSAC(OBS, ACT, [0], HYPER)
    clean, noisy = _buffer([5, 12], seed=1), _buffer([5, 12], seed=1)
    noisy._data["obs"][:5] += 50.0
    noisy._data["next_obs"][:5] += 50.0
    for buf in (clean, noisy):
        buf.rng = np.random.default_rng(7)
    a, mask_a = _batch(clean, 1, 30, 6)
    b, mask_b = _batch(noisy, 1, 30, 6)
    later = a["obs"][0, :, 0, 0] >= 5
    assert later.any() and not later.all()
    keep = {k: v[:, later] for k, v in a.items()}
    keep_b = {k: v[:, later] for k, v in b.items()}
    la, lb = _losses(sac, keep, mask_a[:, later]), _losses(sac, keep_b, mask_b[:, later])
    for k in ("critic_loss", "actor_loss"):
        torch.testing.assert_close(la[k], lb[k], rtol=0, atol=0)
    # ... while a perturbed observation inside the segments does change the loss.
    moved = {**keep, "obs": keep["obs"] + 1.0}
    assert not torch.equal(_losses(sac, moved, mask_a[:, later])["critic_loss"], la["critic_loss"])


def test_encoder_inputs_are_the_first_step_then_each_next_observation():
    batch, _ = _batch(_buffer([8]), 1, 4, 3)
    z = encoder_inputs(batch)
    assert z.shape == (1, 4, 4, OBS + ACT + 1)
    torch.testing.assert_close(z[:, :, 0, :OBS], batch["obs"][:, :, 0])
    torch.testing.assert_close(z[:, :, 1:, :OBS], batch["next_obs"])
    torch.testing.assert_close(z[:, :, 1:, OBS : OBS + ACT], batch["action"])
    torch.testing.assert_close(z[:, :, 1:, -1], batch["reward"])


def test_a_seeds_update_does_not_depend_on_its_neighbours():
    buf = _buffer([20, 20])
    alone = RecurrentSAC(OBS, ACT, [4], HYPER)
    among = RecurrentSAC(OBS, ACT, [1, 4], HYPER)
    for _ in range(3):
        batch, mask = _batch(buf, 1, 4, 5)
        other, other_mask = _batch(buf, 1, 4, 5)
        alone.update(batch, mask)
        among.update({k: torch.cat([other[k], batch[k]]) for k in batch},
                     torch.cat([other_mask, mask]))  # fmt: skip
    for a, b in zip(alone.actor.parameters(), among.actor.parameters(), strict=True):
        torch.testing.assert_close(a[0], b[1], rtol=0, atol=1e-6)


@pytest.mark.parametrize("field", ["seq_len", "seq_batch"])
def test_sequence_settings_below_one_are_refused(field):
    from confounded_envs.benchmark.config import SACConfig
    from confounded_envs.errors import UserError

    with pytest.raises(UserError, match=f"{field} must be an integer > 0, got 0"):
        SACConfig(**{field: 0})


def _stepped(encoder, z: torch.Tensor) -> torch.Tensor:
    """An encoder's states over inputs ``z`` ``(n, B, T, d)``, one step at a time."""
    h, hs = encoder.zeros(z.shape[1]), []
    for t in range(z.shape[2]):
        h = encoder.step(z[:, :, t], h)
        hs.append(h)
    return torch.stack(hs, 2)


def test_each_loss_is_its_documented_equation_over_the_valid_steps():
    """The module doc's equations, written out by hand for 2 seeds with padding and a
    termination: the target's next state and action, (1 - terminated), the actor on its
    own states, means over the valid steps only."""
    n, b, length = 2, 2, 4
    sac = RecurrentSAC(OBS, ACT, [0, 1], HYPER)  # the actor every update
    g = torch.Generator().manual_seed(3)
    batch = {
        "obs": torch.randn(n, b, length, OBS, generator=g),
        "action": torch.rand(n, b, length, ACT, generator=g) * 2 - 1,
        "reward": torch.randn(n, b, length, generator=g),
        "next_obs": torch.randn(n, b, length, OBS, generator=g),
        "prev_action": torch.rand(n, b, length, ACT, generator=g) * 2 - 1,
        "prev_reward": torch.randn(n, b, length, generator=g),
        "terminated": torch.zeros(n, b, length),
    }
    batch["terminated"][0, 0, 3] = batch["terminated"][1, 1, 1] = 1.0
    mask = torch.ones(n, b, length, dtype=torch.bool)
    mask[0, 1, 2:] = mask[1, 1, 2:] = mask[1, 0, 3:] = False  # 6 and 5 valid steps
    ref = copy.deepcopy(sac)  # the nets and noise streams before the update
    out = sac.update(batch, mask)

    first = torch.cat([batch["obs"][:, :, :1], batch["prev_action"][:, :, :1],
                       batch["prev_reward"][:, :, :1, None]], -1)  # fmt: skip
    rest = torch.cat([batch["next_obs"], batch["action"], batch["reward"][..., None]], -1)
    z = torch.cat([first, rest], 2)  # z_0 = (o_0, a_-1, r_-1), z_j+1 = (o'_j, a_j, r_j)
    flat = b * length
    with torch.no_grad():
        ha, hc, ht = (_stepped(e, z) for e in (ref.actor.encoder, ref.critic.encoder,
                                               ref.critic_target.encoder))  # fmt: skip
        now, nxt = (
            (lambda hs: hs[:, :, :-1].reshape(n, flat, -1)),
            (lambda hs: hs[:, :, 1:].reshape(n, flat, -1)),
        )
        next_a, next_logp = ref.actor.head.sample(nxt(ha), ref.noise(flat))
        q_next = ref.critic_target.heads(nxt(ht), next_a).min(dim=1).values
        done, r = batch["terminated"].reshape(n, flat), batch["reward"].reshape(n, flat)
        y = r + HYPER.gamma * (1 - done) * (q_next - HYPER.alpha * next_logp)
        q = ref.critic.heads(now(hc), batch["action"].reshape(n, flat, -1))
        valid = mask.reshape(n, flat)
        critic = [0.5 * sum(((q[i, k] - y[i])[valid[i]] ** 2).mean() for k in (0, 1))
                  for i in range(n)]  # fmt: skip
        a, logp = ref.actor.head.sample(now(ha), ref.noise(flat))
        q_pi = sac.critic.heads(now(hc), a).min(dim=1).values  # the critic just updated
        actor = [(HYPER.alpha * logp[i] - q_pi[i])[valid[i]].mean() for i in range(n)]
    torch.testing.assert_close(out["critic_loss"], torch.stack(critic))
    torch.testing.assert_close(out["actor_loss"], torch.stack(actor))
