"""The protocol's evaluation: deterministic episodes on separately seeded eval envs.

Evaluation seeds depend only on (run seed, eval index), so reruns evaluate on
the same episodes, and every method is evaluated on the same episodes at the
same point of training (common random numbers across methods). They are drawn
in ``[2**31, 2**32)`` while training seeds are below ``2**31``: the two sets
never meet.

Bring your own algorithm::

    from confounded_envs.benchmark import ResultWriter, evaluate_policy, make_eval_env

    env = make_eval_env("ConfoundedHopper-v5-mask2")
    writer = ResultWriter("runs/bench", "ConfoundedHopper-v5-mask2", "my_algo", seed=0)
    for step in range(5_000, 1_000_001, 5_000):
        ...  # train my_policy for 5000 steps
        returns = evaluate_policy(my_policy, env, n_episodes=10, run_seed=0,
                                  eval_index=step // 5_000)
        writer.write_eval(step, returns)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from confounded_envs.benchmark.config import MAX_TRAIN_SEED

__all__ = ["eval_seeds", "eval_index_of", "evaluate_policy", "resume_seed"]

Policy = Callable[[np.ndarray], Any]
_EVAL_TAG, _RESUME_TAG = 0xE7A1, 0x5E5E  # keep the two seed streams apart


def eval_seeds(run_seed: int, eval_index: int, n_episodes: int) -> list[int]:
    """The reset seeds of evaluation ``eval_index`` of the run with seed ``run_seed``."""
    state = np.random.SeedSequence([_EVAL_TAG, run_seed, eval_index]).generate_state(n_episodes)
    return [int(s) | MAX_TRAIN_SEED for s in state]


def eval_index_of(timesteps: int, eval_every: int) -> int:
    """Evaluation ``k`` happens at step ``k * eval_every``; an off-grid final one rounds up."""
    return -(-timesteps // eval_every)


def resume_seed(run_seed: int, timesteps: int) -> int:
    """Seed of the training env and RNGs when a run resumes at ``timesteps``.

    Derived, so a resumed run is reproducible from its snapshot; below ``2**31``,
    so it is never an evaluation seed.
    """
    state = np.random.SeedSequence([_RESUME_TAG, run_seed, timesteps]).generate_state(1)
    return int(state[0]) % MAX_TRAIN_SEED


def _episode_return(policy: Policy, env: gym.Env, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        # A shaped env keeps the true reward here; the protocol scores only that.
        total += float(info.get("original_reward", reward))
        done = terminated or truncated
    return total


def evaluate_policy(
    policy: Policy,
    env: gym.Env | str,
    *,
    n_episodes: int = 10,
    run_seed: int = 0,
    eval_index: int = 0,
    seeds: Sequence[int] | None = None,
) -> np.ndarray:
    """Returns of ``n_episodes`` episodes of ``policy`` (any callable ``obs -> action``).

    Args:
        policy: deterministic for the protocol, e.g.
            ``lambda o: model.predict(o, deterministic=True)[0]``.
        env: an env from :func:`make_eval_env`, or a confounded ID (made unshaped here).
        n_episodes, run_seed, eval_index: pick the episodes via :func:`eval_seeds`.
        seeds: explicit reset seeds instead (then ``n_episodes`` is ``len(seeds)``).

    Returns:
        the undiscounted true return of each episode, shape ``(n_episodes,)``.
    """
    if isinstance(env, str):
        from confounded_envs.benchmark.envs import make_eval_env

        own = make_eval_env(env)
        try:
            return evaluate_policy(
                policy,
                own,
                n_episodes=n_episodes,
                run_seed=run_seed,
                eval_index=eval_index,
                seeds=seeds,
            )
        finally:
            own.close()
    seeds = list(seeds) if seeds is not None else eval_seeds(run_seed, eval_index, n_episodes)
    return np.array([_episode_return(policy, env, s) for s in seeds], dtype=np.float64)
