"""Plant models behind one interface, :class:`EulerLagrangeModel`; the controller sees none of them."""
from el_core.models.base import GRAVITY, EulerLagrangeModel, ModelError, Vector
from el_core.models.two_link import TwoLinkArm, arm_points

__all__ = ["GRAVITY", "EulerLagrangeModel", "ModelError", "TwoLinkArm", "Vector", "arm_points"]
