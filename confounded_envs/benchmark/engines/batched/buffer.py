"""One seed's replay buffer: numpy arrays grown on demand, its own sampling RNG.

A buffer stores what SAC's update needs: observation, action (in ``[-1, 1]``, as the
actor emits it), the reward the learner sees (shaped, for the PBRS arms), the next
observation and whether the episode *terminated* (a time-limit truncation bootstraps,
as in SB3 with ``handle_timeout_termination``). It starts small and doubles up to
``capacity`` (SB3 allocates the whole ``buffer_size`` up front: 100 MB for a 3,000-step
run), then overwrites the oldest transitions.

For snapshots a buffer hands out the transitions added since the last snapshot as one
chunk (:meth:`chunk`); replaying the chunks in order (:meth:`add_chunk`) rebuilds it, so
each snapshot writes only what is new.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ReplayBuffer", "FIELDS"]

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")
_START = 1024  # first allocation, transitions


class ReplayBuffer:
    """Transitions of one seed.

    A subclass stores more per transition by extending :attr:`fields` and
    :meth:`_shapes` (the recurrent engine's sequence buffer does).

    Args:
        obs_dim, act_dim: sizes of one observation and one action.
        capacity: the most transitions kept (``buffer_size``).
        rng: the seed's numpy generator; draws the sampled indices.
    """

    fields: tuple[str, ...] = FIELDS

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, rng: np.random.Generator):
        self.obs_dim, self.act_dim, self.capacity, self.rng = obs_dim, act_dim, capacity, rng
        self.added = 0  # transitions ever added; the newest sits at (added - 1) % capacity
        self._data = self._empty(min(_START, capacity))

    def _shapes(self) -> dict[str, tuple[tuple[int, ...], type]]:
        """Each field's shape per transition, and its dtype."""
        o, a = (self.obs_dim,), (self.act_dim,)
        f32 = np.float32
        return {"obs": (o, f32), "action": (a, f32), "reward": ((), f32), "next_obs": (o, f32),
                "terminated": ((), f32)}  # fmt: skip

    def _empty(self, n: int) -> dict[str, np.ndarray]:
        return {k: np.zeros((n, *s), dtype) for k, (s, dtype) in self._shapes().items()}

    def __len__(self) -> int:
        return min(self.added, self.capacity)

    def _grow(self) -> None:
        size = len(self._data["reward"])
        new = self._empty(min(2 * size, self.capacity))
        for k, v in self._data.items():
            new[k][:size] = v
        self._data = new

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
    ) -> None:
        if self.added < self.capacity and self.added == len(self._data["reward"]):
            self._grow()
        i = self.added % self.capacity
        d = self._data
        d["obs"][i], d["action"][i], d["reward"][i] = obs, action, reward
        d["next_obs"][i], d["terminated"][i] = next_obs, float(terminated)
        self.added += 1

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Uniform with replacement over the stored transitions, from this seed's RNG."""
        return self.rng.integers(0, len(self), size=batch_size)

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: v[idx] for k, v in self._data.items()}

    # -- snapshots -------------------------------------------------------------------
    def chunk(self, start: int) -> dict[str, np.ndarray]:
        """The transitions added since ``start`` (an ``added`` count), oldest first.

        Raises:
            ValueError: some of them were overwritten since (``added - start > capacity``).
        """
        n = self.added - start
        if n > self.capacity:
            raise ValueError(f"{n} transitions since {start}, more than the capacity")
        idx = np.arange(start, self.added) % self.capacity
        return {k: v[idx] for k, v in self._data.items()}

    def add_chunk(self, chunk: dict[str, np.ndarray]) -> None:
        """Append a chunk from :meth:`chunk` (as if its transitions were added one by one)."""
        n = len(chunk["reward"])
        for k in self.fields:
            if chunk[k].shape[1:] != self._data[k].shape[1:] or len(chunk[k]) != n:
                raise ValueError(f"chunk field {k!r} has shape {chunk[k].shape}")
        # Only what would survive the overwriting is copied.
        skip = max(0, n - self.capacity)
        while len(self._data["reward"]) < min(self.added + n, self.capacity):
            self._grow()
        idx = (self.added + np.arange(skip, n)) % self.capacity
        for k in self.fields:
            self._data[k][idx] = chunk[k][skip:]
        self.added += n
