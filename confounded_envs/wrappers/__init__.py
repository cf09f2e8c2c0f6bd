"""Wrappers of confounded_envs: one kind per module.

- :class:`MaskObservation`: hide observation dims (the confounders), keep them in ``info``.
- :class:`PotentialShapedReward`: potential-based reward shaping.
- :class:`TrueReturnInfo`: the true reward and return in ``info`` of an unshaped env.
- ``confounded_envs.wrappers.vector``: their batched twins.
"""

from confounded_envs.wrappers.mask_observation import MaskObservation
from confounded_envs.wrappers.shaping import PotentialShapedReward
from confounded_envs.wrappers.true_return import TrueReturnInfo

__all__ = ["MaskObservation", "PotentialShapedReward", "TrueReturnInfo"]
