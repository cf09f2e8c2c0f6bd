"""One seed's replay buffer of the recurrent engine: transitions, sampled as segments.

It is the batched engine's :class:`ReplayBuffer` (growth, overwriting, snapshot chunks)
with three more fields a transition: the previous action and reward (the encoder's
input beside the observation; zeros at an episode's first step) and the episode's
number. :meth:`SequenceBuffer.sample_segments` draws ``B`` start transitions uniformly
and takes up to ``L`` consecutive transitions from each, **never past its episode's
end**: a segment is cut where the episode number changes (or where the stored data
ends), and the rest of its ``L`` slots is padding, zero and marked invalid in the mask
that every loss applies. Episode numbers only grow, so an overwritten slot (a newer
episode) also cuts a segment.
"""

from __future__ import annotations

import numpy as np

from confounded_envs.benchmark.engines.batched.buffer import FIELDS, ReplayBuffer

__all__ = ["SEQUENCE_FIELDS", "SequenceBuffer"]

SEQUENCE_FIELDS = (*FIELDS, "prev_action", "prev_reward", "episode")


class SequenceBuffer(ReplayBuffer):
    """Transitions of one seed, with what a segment of history needs."""

    fields = SEQUENCE_FIELDS

    def _shapes(self) -> dict[str, tuple[tuple[int, ...], type]]:
        shapes = super()._shapes()
        shapes.update(prev_action=((self.act_dim,), np.float32), prev_reward=((), np.float32),
                      episode=((), np.int64))  # fmt: skip
        return shapes

    def add_step(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        prev_action: np.ndarray,
        prev_reward: float,
        episode: int,
    ) -> None:
        """Store one transition of episode number ``episode`` (numbers only grow)."""
        i = self.added % self.capacity
        self.add(obs, action, reward, next_obs, terminated)
        d = self._data
        d["prev_action"][i], d["prev_reward"][i], d["episode"][i] = (
            prev_action,
            prev_reward,
            episode,
        )

    def sample_segments(self, batch: int, length: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """``batch`` segments of at most ``length`` transitions, from this seed's RNG.

        Returns:
            the fields, each ``(batch, length, ...)`` (zero where padded), and the mask
            ``(batch, length)``: True for a transition of the segment's own episode. The
            first slot is always valid and the valid slots are a prefix.
        """
        n = len(self)
        if n == 0:
            raise ValueError("sampling from an empty buffer")
        starts = (self.added - n) + self.rng.integers(0, n, size=batch)  # logical positions
        pos = starts[:, None] + np.arange(length)
        first = (starts % self.capacity)[:, None]
        stored = pos < self.added
        # Not yet added: the start's own slot (the arrays may not reach that far yet).
        ring = np.where(stored, pos % self.capacity, first)
        episode = self._data["episode"]
        valid = stored & (episode[ring] == episode[first])
        # Episodes are contiguous in the order of adding, so the valid slots are a prefix;
        # cumprod makes that so even for a (never stored) repeated episode number.
        valid = np.cumprod(valid, axis=1).astype(bool)
        ring = np.where(valid, ring, first)
        data = {k: v[ring] for k, v in self._data.items()}
        for v in data.values():
            v[~valid] = 0
        return data, valid
