"""Numerical core of hand_rig: numpy, scipy and the standard library only.

Public API (documented in docs/api.md)::

    from hand_rig.core import PostureModel, Skeleton, HandRigError
    model = PostureModel.default()
    res = model.solve(torques={"index.mcp.flex": 30.0}, pins={"middle.pip.flex": 45.0})
    res.angles_deg, res.energy, res.inner_torques, res.warnings
"""

from .errors import HandRigError
from .fk import joint_positions, keypoints, link_euler_deg, link_frames
from .model import Constraint, PostureModel
from .skeleton import (
    DOF_NAMES,
    KEYPOINT_NAMES,
    LINK_NAMES,
    PARENTS,
    POINT_NAMES,
    POSE_DOF_NAMES,
    Skeleton,
)
from .solver import BatchResult, PostureResult

__all__ = [
    "BatchResult", "Constraint", "DOF_NAMES", "HandRigError", "KEYPOINT_NAMES", "LINK_NAMES",
    "PARENTS", "POINT_NAMES", "POSE_DOF_NAMES", "PostureModel", "PostureResult", "Skeleton",
    "joint_positions", "keypoints", "link_euler_deg", "link_frames",
]
