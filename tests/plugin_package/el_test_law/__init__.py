"""A controller plugin as a user would ship one: its own package, outside the project, that
registers a law under the entry-point group el_network.controllers (docs/architecture.md,
"Controller plugins")."""
from el_core.control_laws import ControlLaw, LawParameter


class HeldPd(ControlLaw):
    """tau = -kp (q - r_hat) - kd (dq - v_hat): a PD law on the agent's own leader estimate."""

    name = "held_pd"
    citation = "tests/plugin_package"
    parameters = (LawParameter("kp", 30.0, 0.0, 1e4, "N m/rad", "stiffness", live=True),
                  LawParameter("kd", 5.0, 0.0, 1e3, "N m s/rad", "damping"))

    def torque(self, x):
        kp, kd = self.values["kp"], self.values["kd"]
        return [-kp * (q - r) - kd * (v - w) for q, r, v, w in zip(x.q, x.r_hat, x.dq, x.v_hat)]


class FailsAt(HeldPd):
    """held_pd until t reaches ``at_s``, then an exception: a plugin with a bug, for the agent's
    one-line stop (tests/test_control_laws.py)."""

    name = "fails_at"
    parameters = (*HeldPd.parameters, LawParameter("at_s", 0.2, 0.0, 1e3, "s", "when it raises"))

    def torque(self, x):
        if x.t >= self.values["at_s"]:
            raise RuntimeError(f"the plugin's own bug at t = {x.t:g} s")
        return super().torque(x)
