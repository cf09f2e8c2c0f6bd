"""The Adroit v1 dense reward as D4RL and the paper have it, whatever gymnasium-robotics says.

gymnasium-robotics 1.2.1 to 1.4.2 flipped the sign of the hand-to-object term of the
dense ``AdroitHandDoor-v1`` and ``AdroitHandRelocate-v1`` rewards (``+0.1 * |palm -
handle|`` where D4RL, gymnasium-robotics 1.2.0 and the paper's data have ``-0.1``), so
an agent is paid to keep its hand away from the handle or the ball
(Farama-Foundation/Gymnasium-Robotics PR 220; fixed only in the ``-v2`` IDs). The
confounded Adroit IDs, the ``full`` arm and the reference scores all build their base
task through :func:`fix_adroit_reward`, which restores the D4RL term on the affected
versions: ``reward - 0.2 * |palm - object|``. ``info["package_reward"]`` keeps the
installed package's value. On 1.2.0 nothing changes.

    >>> from confounded_envs.wrappers.adroit_reward import ADROIT_OBJECT_SITES
    >>> sorted(ADROIT_OBJECT_SITES)
    ['AdroitHandDoor-v1', 'AdroitHandRelocate-v1']
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

__all__ = ["ADROIT_OBJECT_SITES", "AdroitD4RLReward", "fix_adroit_reward", "sign_bug_present"]

# base task -> the env attributes of (the palm site, the object: site or body)
ADROIT_OBJECT_SITES = {
    "AdroitHandDoor-v1": ("grasp_site_id", ("site", "handle_site_id")),
    "AdroitHandRelocate-v1": ("S_grasp_site_id", ("body", "obj_body_id")),
}
_FIRST_BUGGY = (1, 2, 1)


def _version_tuple(text: str) -> tuple[int, ...]:
    parts = []
    for p in text.split(".")[:3]:
        digits = "".join(c for c in p if c.isdigit())
        parts.append(int(digits or 0))
    return tuple(parts)


def sign_bug_present() -> bool:
    """Whether the installed gymnasium-robotics has the flipped hand-to-object term."""
    try:
        return _version_tuple(version("gymnasium-robotics")) >= _FIRST_BUGGY
    except PackageNotFoundError:
        return False


class AdroitD4RLReward(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs
):
    """Restore D4RL's ``-0.1 * |palm - object|`` term of an Adroit v1 dense reward."""

    def __init__(self, env: gym.Env, base_id: str):
        gym.utils.RecordConstructorArgs.__init__(self, base_id=base_id)
        gym.Wrapper.__init__(self, env)
        self._palm, (self._kind, self._obj) = ADROIT_OBJECT_SITES[base_id]

    def hand_to_object(self) -> float:
        """``|palm - object|`` in the current state (the term's distance)."""
        u: Any = self.env.unwrapped
        palm = u.data.site_xpos[getattr(u, self._palm)]
        xpos = u.data.site_xpos if self._kind == "site" else u.data.xpos
        return float(np.linalg.norm(palm - xpos[getattr(u, self._obj)]))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["package_reward"] = np.float64(reward)
        # +0.1 d in the package, -0.1 d in D4RL: subtract 0.2 d.
        return obs, float(reward) - 0.2 * self.hand_to_object(), terminated, truncated, info


def fix_adroit_reward(env: gym.Env, base_id: str) -> gym.Env:
    """``env`` with D4RL's reward where ``base_id`` is an affected Adroit task on an
    affected gymnasium-robotics; else ``env`` itself."""
    if base_id in ADROIT_OBJECT_SITES and sign_bug_present():
        return AdroitD4RLReward(env, base_id)
    return env
