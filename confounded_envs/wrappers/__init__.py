"""Wrappers of confounded_envs: one kind per module.

- :class:`MaskObservation`: hide observation dims (the confounders), keep them in ``info``.
- :class:`PotentialShapedReward`: potential-based reward shaping.
- ``confounded_envs.wrappers.vector``: their batched twins.
"""

from confounded_envs.wrappers.mask_observation import MaskObservation
from confounded_envs.wrappers.shaping import PotentialShapedReward

__all__ = ["MaskObservation", "PotentialShapedReward"]
