"""Recording whole episodes of a policy, and the scripted random policies."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from confounded_envs.errors import UserError

__all__ = [
    "Policy",
    "action_box",
    "record_episodes",
    "random_policy_returns",
    "returns",
    "scaled_random",
]

Policy = Callable[[np.ndarray], np.ndarray]


def record_episodes(
    env: gym.Env,
    policy: Policy,
    *,
    n_steps: int | None = None,
    n_episodes: int | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Run whole episodes of ``policy`` until ``n_episodes`` or at least ``n_steps`` steps.

    Episode ``k`` starts from ``env.reset(seed=seed + k)``. Each episode is a dict with
    ``observations`` (T+1 rows), ``actions``, ``rewards``, ``terminations``,
    ``truncations`` (T rows) and ``seed``: what :func:`potentials.minari_io.write_dataset`
    takes.
    """
    if (n_steps is None) == (n_episodes is None):
        raise UserError("give exactly one of n_steps and n_episodes.")
    episodes: list[dict[str, Any]] = []
    total = 0
    while (n_episodes is not None and len(episodes) < n_episodes) or (
        n_steps is not None and total < n_steps
    ):
        episodes.append(_episode(env, policy, seed + len(episodes)))
        total += len(episodes[-1]["rewards"])
    return episodes


def _episode(env: gym.Env, policy: Policy, seed: int) -> dict[str, Any]:
    obs, _ = env.reset(seed=seed)
    Os, A, R, TE, TR = [obs], [], [], [], []
    while True:
        act = np.asarray(policy(obs), dtype=np.float32)
        obs, r, te, tr, _ = env.step(act)
        Os.append(obs)
        A.append(act)
        R.append(float(r))
        TE.append(bool(te))
        TR.append(bool(tr))
        if te or tr:
            break
    return {
        "observations": np.asarray(Os, dtype=np.float64),
        "actions": np.asarray(A, dtype=np.float32),
        "rewards": np.asarray(R, dtype=np.float64),
        "terminations": np.asarray(TE, dtype=bool),
        "truncations": np.asarray(TR, dtype=bool),
        "seed": seed,
    }


def action_box(env: gym.Env) -> gym.spaces.Box:
    """``env``'s action space, which the scripted random policies need to be a Box."""
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        name = env.spec.id if env.spec is not None else type(env).__name__
        raise UserError(
            f"{name} has action space {space}, but the scripted random policies need a "
            "continuous (Box) action space."
        )
    return space


def scaled_random(
    space: gym.spaces.Box, scales: Sequence[float], seed: int
) -> Callable[[int], Policy]:
    """Policy factory: for episode k, actions are scales[k % len] * uniform(low, high)."""
    rng = np.random.default_rng(seed)
    mid, half = (space.high + space.low) / 2, (space.high - space.low) / 2

    def make(k: int) -> Policy:
        s = scales[k % len(scales)]
        return lambda obs: (mid + s * half * rng.uniform(-1, 1, size=space.shape)).astype(
            np.float32
        )

    return make


def random_policy_returns(env: gym.Env, n_episodes: int, seed: int) -> np.ndarray:
    """Returns of the uniform random policy (Minari's ``ref_min_score`` convention)."""
    rng = np.random.default_rng(seed)
    space = action_box(env)
    eps = record_episodes(
        env,
        lambda o: np.asarray(rng.uniform(space.low, space.high)),
        n_episodes=n_episodes,
        seed=seed,
    )
    return np.array([e["rewards"].sum() for e in eps])


def returns(episodes: Sequence[dict]) -> np.ndarray:
    """Undiscounted return of each episode."""
    return np.array([float(np.sum(e["rewards"])) for e in episodes])
