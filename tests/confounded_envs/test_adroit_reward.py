"""The Adroit IDs' dense reward is D4RL's (and gymnasium-robotics 1.2.0's), term by term.

gymnasium-robotics 1.2.1-1.4.2 pays +0.1 |palm - object| where D4RL charges -0.1 |palm -
object| (Gymnasium-Robotics PR 220); the IDs restore D4RL's sign.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import confounded_envs  # noqa: F401
from confounded_envs.registration import make_base
from confounded_envs.wrappers.adroit_reward import sign_bug_present

pytest.importorskip("gymnasium_robotics", reason="the adroit extra")
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _door_terms(u) -> float:
    """D4RL's AdroitHandDoor dense reward, from the simulator state."""
    handle, palm = u.data.site_xpos[u.handle_site_id], u.data.site_xpos[u.grasp_site_id]
    door = float(u.data.qpos[u.door_hinge_addrs])
    r = -0.1 * np.linalg.norm(palm - handle)  # get to the handle
    r += -0.1 * (door - 1.57) ** 2  # open the door
    r += -1e-5 * np.sum(u.data.qvel**2)  # velocity cost
    r += 2.0 * (door > 0.2) + 8.0 * (door > 1.0) + 10.0 * (door > 1.35)  # bonuses
    return float(r)


def _relocate_terms(u) -> float:
    """D4RL's AdroitHandRelocate dense reward, from the simulator state."""
    obj = u.data.xpos[u.obj_body_id]
    palm, target = u.data.site_xpos[u.S_grasp_site_id], u.data.site_xpos[u.target_obj_site_id]
    r = -0.1 * np.linalg.norm(palm - obj)  # take the hand to the object
    if obj[2] > 0.04:  # lifted: bonus, then hand and object towards the target
        r += 1.0 - 0.5 * np.linalg.norm(palm - target) - 0.5 * np.linalg.norm(obj - target)
    d = np.linalg.norm(obj - target)
    r += 10.0 * (d < 0.1) + 20.0 * (d < 0.05)
    return float(r)


@pytest.mark.parametrize(
    "env_id, base, terms",
    [
        ("ConfoundedAdroitHandDoor-v1-mask1", "AdroitHandDoor-v1", _door_terms),
        ("ConfoundedAdroitHandRelocate-v1-mask36", "AdroitHandRelocate-v1", _relocate_terms),
    ],
)
def test_confounded_and_full_state_envs_pay_d4rls_reward(env_id, base, terms):
    for env in (gym.make(env_id), make_base(base)):
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(25):
            _, r, *_, info = env.step(env.action_space.sample())
            assert r == pytest.approx(terms(env.unwrapped), abs=1e-9)
            if sign_bug_present():  # the package's own reward differs by the flipped term
                assert "package_reward" in info and info["package_reward"] != pytest.approx(r)
        env.close()


def test_other_tasks_are_built_unwrapped():
    env = make_base("Hopper-v5")
    assert "AdroitD4RLReward" not in str(env)
