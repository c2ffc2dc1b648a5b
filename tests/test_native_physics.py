"""The compiled plant step of URDF agents (el_core.native): its ABA against pinocchio's on every
registry robot and on joint kinds the registry lacks, its period against the Python loop it
replaces, and the choice between them."""
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from el_core import follower, native
from el_core.controller import ConsensusInput, ControllerGains
from el_core.models.robots import ROBOTS, robot
from el_core.models.urdf import Perturbation, UrdfModel, UrdfSpec, build_model
from el_core.plant import SinusoidalDisturbance

pytestmark = pytest.mark.skipif(native.library() is None, reason="no C compiler on this machine")

PERTURBED = Perturbation(payload_kg=1.5, payload_xyz=(0.0, 0.02, 0.05), link_mass_scale=1.2)

# A tree the registry has none of: a prismatic joint, a revolute joint about a slanted axis and
# a branch (two joints on one body), with its moving bodies off their joints' axes.
TREE_URDF = """<robot name="tree">
  <link name="base"/>
  <link name="slider"><inertial><origin xyz="0.01 0.02 0.1"/><mass value="2.0"/>
    <inertia ixx="0.05" iyy="0.04" izz="0.03" ixy="0.001" ixz="0.0" iyz="0.002"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0.2 0.0 0.01" rpy="0.1 0.2 0.3"/><mass value="1.2"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.02" ixy="0.0" ixz="0.001" iyz="0.0"/></inertial></link>
  <link name="twig"><inertial><origin xyz="0.0 0.1 0.0"/><mass value="0.4"/>
    <inertia ixx="0.003" iyy="0.002" izz="0.003" ixy="0.0" ixz="0.0" iyz="0.0"/></inertial></link>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="slider"/>
    <origin xyz="0 0 0.1" rpy="0 0.3 0"/><axis xyz="0 0 1"/><limit effort="100" velocity="1" lower="-1" upper="1"/></joint>
  <joint name="turn" type="revolute"><parent link="slider"/><child link="arm"/>
    <origin xyz="0.05 0 0.2" rpy="0.4 0 0.1"/><axis xyz="0 0.6 0.8"/><limit effort="50" velocity="2" lower="-3" upper="3"/></joint>
  <joint name="side" type="revolute"><parent link="slider"/><child link="twig"/>
    <origin xyz="0 0.1 0.1"/><axis xyz="1 0 0"/><limit effort="20" velocity="2" lower="-3" upper="3"/></joint>
</robot>
"""


def _robot(name, perturbation=None):
    path, locked = robot(name)
    return build_model(UrdfSpec(str(path), locked, perturbation or Perturbation(), robot=name, armature=(0.1,)))


def _worst_relative_gap(model, seed=0, samples=40):
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        q, dq, tau = rng.uniform(-2, 2, model.dof), rng.uniform(-3, 3, model.dof), rng.uniform(-50, 50, model.dof)
        ours = native.aba(model, q, dq, tau)
        theirs = np.asarray(model._pin.aba(model._model, model._data, q, dq, tau))
        worst = max(worst, float(np.max(np.abs(ours - theirs)) / np.max(np.abs(theirs))))
    return worst


@pytest.mark.parametrize("name", sorted(ROBOTS))
@pytest.mark.parametrize("perturbation", [Perturbation(), PERTURBED], ids=["as-described", "payload-and-links"])
def test_the_compiled_aba_gives_pinocchios_accelerations(name, perturbation):
    assert _worst_relative_gap(_robot(name, perturbation)) < 1e-12


def test_the_compiled_aba_knows_prismatic_slanted_and_branching_joints(tmp_path):
    path = tmp_path / "tree.urdf"
    path.write_text(TREE_URDF)
    model = UrdfModel(UrdfSpec(str(path), armature=(0.02,)))
    joints, _ = model.tree()
    assert [j.prismatic for j in joints] == [True, False, False]
    assert [j.parent for j in joints] == [-1, 0, 0]
    assert _worst_relative_gap(model) < 1e-12


def test_wrong_accelerations_would_be_seen():
    """The comparison above fails for a plant that is not the URDF's: the bar is not loose."""
    model, heavier = _robot("panda"), _robot("panda", Perturbation(link_mass_scale=1.0 + 1e-9))
    rng = np.random.default_rng(3)
    q, dq, tau = rng.uniform(-2, 2, 7), rng.uniform(-3, 3, 7), rng.uniform(-50, 50, 7)
    ours = native.aba(heavier, q, dq, tau)
    theirs = np.asarray(model._pin.aba(model._model, model._data, q, dq, tau))
    assert np.max(np.abs(ours - theirs)) / np.max(np.abs(theirs)) > 1e-10


@pytest.mark.parametrize("epsilon", [None, 0.01], ids=["sign-law", "continuous-law"])
@pytest.mark.parametrize("limited", [False, True], ids=["no-limits", "urdf-ratings"])
@pytest.mark.parametrize("hold", [1, 5], ids=["fresh-torque", "held-torque"])
def test_a_compiled_period_follows_the_python_loop_to_rounding(epsilon, limited, hold):
    model = _robot("panda", Perturbation(payload_kg=0.5, viscous=(0.5,) * 7, coulomb=(1.0,) * 7))
    disturbance = SinusoidalDisturbance.paper(3, 7)
    limit = tuple(model.effort_limits()) if limited else None
    gains = ControllerGains(0.103, 1440.0, 6.0, epsilon)
    q, dq = (0.1, 0.9, -0.5, -2.0, 0.3, 1.2, 0.5), (-0.5, -0.6, 0.0, 0.2, 0.0, 0.1, -0.2)
    r_hat, v_hat = tuple(x + 0.05 for x in q), tuple(0.5 * x for x in dq)
    consensus = ConsensusInput(5.0, tuple(5.0 * (a + 0.103 * b) + 0.01 for a, b in zip(q, dq)))
    compiled = native.compiled_period(model, disturbance, limit)
    ours = compiled(q, dq, r_hat, v_hat, consensus, gains, 0.3, 5e-5, 20, hold)
    theirs = follower.urdf_substeps(model, disturbance, limit, q, dq, r_hat, v_hat, consensus, gains, 0.3, 5e-5, 20,
                                    hold)
    for got, want in zip(ours, theirs):
        assert np.allclose(got, want, rtol=1e-11, atol=1e-11)
    if limited:
        assert max(abs(x) / 20 for x in ours[2]) <= max(model.effort_limits()) * (1 + 1e-12)
        assert ours[2] != ours[3]  # the ratings clipped what the law asked
    if hold > 1:   # a held torque is not the fresh one
        fresh = compiled(q, dq, r_hat, v_hat, consensus, gains, 0.3, 5e-5, 20, 1)
        assert not np.allclose(fresh[3], ours[3], rtol=1e-6, atol=0.0)


def _choice(env_extra, cache):
    env = {**os.environ, "XDG_CACHE_HOME": str(cache), **env_extra}
    code = ("from el_core import native, follower; from el_core.models.robots import robot;"
            "from el_core.models.urdf import UrdfSpec, build_model; from el_core.plant import SinusoidalDisturbance;"
            "p, l = robot('ur5'); m = build_model(UrdfSpec(str(p), l));"
            "f = follower.urdf_period(m, SinusoidalDisturbance.none(6), None);"
            "print(type(f).__name__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip(), done.stderr.strip()


@pytest.mark.cli
def test_the_compiled_step_is_built_once_and_the_python_loop_runs_where_it_cannot_be(tmp_path):
    assert _choice({}, tmp_path) == ("CompiledPeriod", "")
    assert len(list((tmp_path / "el-network" / "native").glob("*.so"))) == 1
    assert _choice({native.PHYSICS_ENV: "python"}, tmp_path) == ("partial", "")
    kind, said = _choice({"CC": "no-such-compiler"}, tmp_path / "elsewhere")
    assert kind == "partial"
    assert said == "el_core.native: the URDF plant runs its Python loop: no C compiler ('no-such-compiler' not on PATH)"
