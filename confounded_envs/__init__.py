"""confounded_envs: confounded continuous-control tasks for Gymnasium.

``import confounded_envs`` registers the IDs of ``registry.yaml``
(``ConfoundedHopper-v5-mask2`` and 17 more). Each hides some observation dims
(the confounders) and can add potential-based reward shaping::

    import gymnasium as gym
    import confounded_envs  # noqa: F401
    env = gym.make("ConfoundedHopper-v5-mask2", shaping="causal")
"""

import warnings
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from confounded_envs.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from confounded_envs.errors import UserError
from confounded_envs.ids import confounded_id, parse_confounded_id
from confounded_envs.masks import Mask, validate_mask
from confounded_envs.potential import FunctionPotential, MLPPotential
from confounded_envs.registration import (
    make_confounded,
    register_all,
    register_confounded,
    registered_ids,
)
from confounded_envs.registry import (
    SHAPING_METHODS,
    CheckpointNotFoundError,
    RegistryError,
)
from confounded_envs.wrappers import MaskObservation, PotentialShapedReward
from confounded_envs.wrappers.shaping import NonFinitePotentialError
from confounded_envs.wrappers.vector import VectorMaskObservation, VectorPotentialShapedReward

try:
    __version__ = version("confounded-envs")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

ENV_IDS = register_all()

__all__ = [
    "ENV_IDS",
    "SHAPING_METHODS",
    "CheckpointError",
    "CheckpointNotFoundError",
    "FunctionPotential",
    "MLPPotential",
    "Mask",
    "MaskObservation",
    "NonFinitePotentialError",
    "PotentialShapedReward",
    "RegistryError",
    "UserError",
    "VectorMaskObservation",
    "VectorPotentialShapedReward",
    "confounded_id",
    "load_checkpoint",
    "make_confounded",
    "parse_confounded_id",
    "register_all",
    "register_confounded",
    "registered_ids",
    "save_checkpoint",
    "validate_mask",
]


def __getattr__(name: str) -> Any:
    if name == "METHODS":  # renamed: benchmark arms are confounded_envs.benchmark.ARMS
        warnings.warn(
            "confounded_envs.METHODS is deprecated; use SHAPING_METHODS", DeprecationWarning, 2
        )
        return SHAPING_METHODS
    raise AttributeError(f"module 'confounded_envs' has no attribute {name!r}")
