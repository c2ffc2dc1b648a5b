"""Plant models behind one interface, :class:`EulerLagrangeModel`; the controller sees none of them."""
from el_core.models.base import GRAVITY, EulerLagrangeModel, ModelBounds, ModelError, Vector, leader_joint_names
from el_core.models.two_link import TwoLinkArm, arm_points


def describe_model(model: EulerLagrangeModel) -> str:
    """A model in a few words, for the command line."""
    describe = getattr(model, "describe", None)
    return describe() if describe is not None else "two-link arm (Table I)"


__all__ = ["GRAVITY", "EulerLagrangeModel", "ModelBounds", "ModelError", "TwoLinkArm", "Vector", "arm_points",
           "describe_model", "leader_joint_names"]
