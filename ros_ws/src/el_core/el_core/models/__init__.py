"""Plant models behind one interface, :class:`EulerLagrangeModel`; the controller sees none of them."""
from el_core.models.base import GRAVITY, EulerLagrangeModel, ModelBounds, ModelError, Vector, leader_joint_names
from el_core.models.two_link import TwoLinkArm, arm_points

__all__ = ["GRAVITY", "EulerLagrangeModel", "ModelBounds", "ModelError", "TwoLinkArm", "Vector", "arm_points",
           "leader_joint_names"]
