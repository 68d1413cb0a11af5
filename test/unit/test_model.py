# SPDX-License-Identifier: Apache-2.0
"""Identity tests of the excavator model: rigid body, linkages, URDF against Table 1."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.kinematics import (
    CylinderKinematics,
    inverse_kinematics,
    tip_position,
)
from exca_funnel_control.model.params import load_machine, Machine, ParameterError
from exca_funnel_control.model.resources import urdf_path

TABLE1_MASS = (86.6, 64.0, 43.0)
TABLE1_INERTIA = (28.0, 10.2, 1.95)
TABLE1_COM = ((0.929, 13.84), (0.485, 10.24), (0.228, -37.03))


@pytest.fixture(scope='module')
def rigid() -> RigidBodyModel:
    return RigidBodyModel()


@pytest.fixture(scope='module')
def kin() -> CylinderKinematics:
    return CylinderKinematics(load_machine())


def working_grid(n: int = 5) -> list[np.ndarray]:
    m = Machine()
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(m.joint_lower_rad, m.joint_upper_rad)]
    return [np.array([a, b, c]) for a in axes[0] for b in axes[1] for c in axes[2]]


def test_urdf_inertial_data_equals_table1() -> None:
    root = ET.parse(urdf_path()).getroot()
    for i, name in enumerate(('boom_link', 'arm_link', 'bucket_link')):
        inertial = root.find(f"./link[@name='{name}']/inertial")
        assert float(inertial.find('mass').get('value')) == TABLE1_MASS[i]
        assert float(inertial.find('inertia').get('iyy')) == TABLE1_INERTIA[i]
        x, _, z = (float(v) for v in inertial.find('origin').get('xyz').split())
        r, a = TABLE1_COM[i]
        assert x == pytest.approx(r * math.cos(math.radians(a)), abs=1e-6)
        assert z == pytest.approx(r * math.sin(math.radians(a)), abs=1e-6)


def test_pinocchio_model_matches_table1_and_limits(rigid: RigidBodyModel) -> None:
    m = load_machine()
    assert tuple(rigid.model.names[1:]) == ('boom_joint', 'arm_joint', 'bucket_joint')
    for i in range(3):
        inertia = rigid.model.inertias[i + 1]
        assert inertia.mass == pytest.approx(TABLE1_MASS[i])
        assert inertia.inertia[1, 1] == pytest.approx(TABLE1_INERTIA[i])
    np.testing.assert_allclose(rigid.model.lowerPositionLimit, m.joint_lower_rad)
    np.testing.assert_allclose(rigid.model.upperPositionLimit, m.joint_upper_rad)
    # link lengths: the arm joint sits L1 along the boom, the bucket joint L2 along the arm
    assert rigid.model.jointPlacements[2].translation[0] == pytest.approx(1.806)
    assert rigid.model.jointPlacements[3].translation[0] == pytest.approx(1.151)


@pytest.mark.parametrize('q', working_grid(4))
def test_mass_matrix_symmetric_positive_definite(rigid: RigidBodyModel, q: np.ndarray) -> None:
    M = rigid.mass_matrix(q)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0.5  # kg m^2: the bucket's own inertia bounds it


def test_coriolis_times_v_equals_rnea_difference(rigid: RigidBodyModel) -> None:
    rng = np.random.default_rng(1)
    for q in working_grid(3):
        v = rng.uniform(-1.0, 1.0, 3)
        lhs = rigid.coriolis(q, v) @ v
        rhs = rigid.rnea(q, v, np.zeros(3)) - rigid.rnea(q, np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(lhs, rhs, atol=1e-9)


def test_mdot_minus_2c_is_skew(rigid: RigidBodyModel) -> None:
    rng = np.random.default_rng(2)
    h = 1e-6
    for q in working_grid(3):
        v = rng.uniform(-1.0, 1.0, 3)
        mdot = (rigid.mass_matrix(q + h * v) - rigid.mass_matrix(q - h * v)) / (2 * h)
        S = mdot - 2.0 * rigid.coriolis(q, v)
        np.testing.assert_allclose(S, -S.T, atol=1e-5)


def test_gravity_torque_by_hand(rigid: RigidBodyModel) -> None:
    """G at q = (0.3, -1.2, -1.0) from the centres of mass by hand: tau_i = g * sum m_k x_k."""
    q = np.array([0.3, -1.2, -1.0])
    g0 = 9.81
    angles = np.cumsum(q)
    L = (1.806, 1.151)
    joints_x = [0.0, L[0] * math.cos(angles[0])]
    joints_x.append(joints_x[1] + L[1] * math.cos(angles[1]))
    com_x = []
    for i, (r, a) in enumerate(TABLE1_COM):
        com_x.append(joints_x[i] + r * math.cos(angles[i] + math.radians(a)))
    expected = [g0 * sum(TABLE1_MASS[k] * (com_x[k] - joints_x[i]) for k in range(i, 3))
                for i in range(3)]
    np.testing.assert_allclose(rigid.gravity(q), expected, rtol=1e-3)


def test_payload_changes_bucket_gravity(rigid: RigidBodyModel) -> None:
    model = RigidBodyModel()
    q = np.array([0.3, -1.2, -1.0])
    g_before = model.gravity(q)
    model.set_payload(30.0, (0.30, 0.05))
    assert model.gravity(q)[2] != pytest.approx(g_before[2])
    model.set_payload(0.0)
    np.testing.assert_allclose(model.gravity(q), g_before)


@pytest.mark.parametrize('i', [0, 1, 2])
def test_moment_arm_matches_finite_difference(kin: CylinderKinematics, i: int) -> None:
    length = (kin.length_1, kin.length_2, kin.length_3)[i]
    arm = (kin.moment_arm_1, kin.moment_arm_2, kin.moment_arm_3)[i]
    h = 1e-6
    for qi in np.linspace(kin.q_lower[i] + 1e-3, kin.q_upper[i] - 1e-3, 41):
        fd = (length(qi + h) - length(qi - h)) / (2 * h)
        assert arm(qi) == pytest.approx(fd, abs=1e-7)


@pytest.mark.parametrize('i', [0, 1])
def test_paper_law_of_cosines_moment_arm(kin: CylinderKinematics, i: int) -> None:
    arm = (kin.moment_arm_1, kin.moment_arm_2)[i]
    for qi in np.linspace(kin.q_lower[i], kin.q_upper[i], 17):
        assert abs(arm(qi)) == pytest.approx(kin.paper_moment_arm(i, qi), rel=1e-9)


def test_moment_arm_signs_and_ranges_match_the_reference_bench(kin: CylinderKinematics) -> None:
    """docs/model.md: +0.07..+0.22 m (boom), -0.07..-0.27 (arm), -0.03..-0.16 (bucket)."""
    expected = ((0.07, 0.22), (-0.275, -0.07), (-0.16, -0.03))
    for i, (lo, hi) in enumerate(expected):
        qs = np.linspace(kin.q_lower[i], kin.q_upper[i], 201)
        arm = (kin.moment_arm_1, kin.moment_arm_2, kin.moment_arm_3)[i]
        arms = np.array([arm(q) for q in qs])
        assert arms.min() >= lo - 0.01 and arms.max() <= hi + 0.01
        assert np.all(np.sign(arms) == np.sign(lo))


def test_stroke_round_trip(kin: CylinderKinematics) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.uniform(kin.q_lower, kin.q_upper)
        y = kin.strokes(q)
        assert np.all(y >= -1e-12) and np.all(y <= kin.stroke_max_m + 1e-12)
        np.testing.assert_allclose(kin.angles_from_strokes(y), q, atol=1e-10)


def test_strokes_past_the_stops_are_clipped(kin: CylinderKinematics) -> None:
    q = kin.angles_from_strokes(np.array([-0.01, 10.0, -1.0]))
    assert np.all(q >= kin.q_lower) and np.all(q <= kin.q_upper)


def test_inverse_kinematics_round_trip() -> None:
    L = (1.806, 1.151, 0.535)
    for x in np.linspace(1.5, 2.4, 7):
        q = inverse_kinematics(x, -0.9, math.radians(-120.0), L)
        np.testing.assert_allclose(tip_position(q, L), [x, -0.9], atol=1e-12)
        assert q[1] < 0.0
        assert math.degrees(q.sum()) == pytest.approx(-120.0)


def test_machine_rejects_bad_values() -> None:
    from exca_funnel_control.model.params import Cylinders, Hydraulics
    with pytest.raises(ParameterError, match='p_supply_Pa'):
        Hydraulics(p_supply_Pa=-1.0)
    with pytest.raises(ParameterError, match='area_rod_m2'):
        Cylinders(area_rod_m2=(5e-3, 7.1e-4, 7.1e-4))
    with pytest.raises(ParameterError, match='joint_lower_rad'):
        Machine(joint_lower_rad=(1.0, -2.8, -3.2), joint_upper_rad=(0.5, -0.4, 0.6))


def test_shipped_machine_yaml_loads_and_equals_defaults() -> None:
    assert load_machine() == Machine()


def test_pinocchio_frames_are_consistent_with_planar_convention(rigid: RigidBodyModel) -> None:
    """Q = 0 puts the tip at L1 + L2 + L3 along +x; q1 = +90 deg lifts it straight up."""
    np.testing.assert_allclose(rigid.tip_position(np.zeros(3)), [1.806 + 1.151 + 0.535, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(rigid.tip_position(np.array([math.pi / 2, 0, 0]))[1],
                               1.806 + 1.151 + 0.535, atol=1e-12)
    assert pin.__version__.startswith('4.')
