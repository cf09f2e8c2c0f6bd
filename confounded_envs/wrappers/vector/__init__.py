"""Vector (batched) twins of the confounded_envs wrappers, under the same names with ``Vector``."""

from confounded_envs.wrappers.vector.mask_observation import VectorMaskObservation
from confounded_envs.wrappers.vector.shaping import VectorPotentialShapedReward
from confounded_envs.wrappers.vector.true_return import VectorTrueReturnInfo

__all__ = ["VectorMaskObservation", "VectorPotentialShapedReward", "VectorTrueReturnInfo"]
