# SPDX-License-Identifier: Apache-2.0
"""The plant's accelerated paths against the exact ones they replace.

Kinematics tables against the exact linkage formulas (over the whole joint range and
the end-stop margin), the scalar simulator loop against its plain reference
(``ExcavatorPlant._reference_step``), the tabulated plant against the exact-kinematics
plant, the planar tip and the scalar Pinocchio calls against Pinocchio, the sensors
against the exact inversion. Speed itself is measured by ``scripts/bench_plant.py``,
not asserted here.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from exca_funnel_control.model.dynamics import RigidBodyModel
from exca_funnel_control.model.kinematics import (
    CylinderKinematics,
    TABLE_ANGLE_ERROR_RAD,
    TABLE_ARM_ERROR_M_PER_RAD,
    TABLE_LENGTH_ERROR_M,
)
from exca_funnel_control.model.params import load_machine
from exca_plant_sim.plant import ExcavatorPlant, PlantSettings
from exca_plant_sim.scenario import PayloadEvent, Scenario, TorqueStep
from exca_plant_sim.sensors import Sensors, SensorSettings

Q0 = np.array([0.3, -1.2, -1.0])


@pytest.fixture(scope='module')
def kin() -> CylinderKinematics:
    return CylinderKinematics(load_machine())


def moving_command(t: float) -> np.ndarray:
    """Valve voltages (V) that move every joint through a good part of its range."""
    return np.array([2.0 * math.sin(3.0 * t), -3.0 * math.sin(2.0 * t + 1.0),
                     4.0 * math.sin(2.5 * t + 2.0)])


# ------------------------------------------------------------------ kinematics tables
@pytest.mark.parametrize('i', [0, 1, 2])
def test_tables_equal_exact_formulas_over_the_range_and_margin(kin: CylinderKinematics,
                                                               i: int) -> None:
    """Dense sweep of the joint range plus TABLE_MARGIN_RAD each side: the bounds hold everywhere.

    About 25 points a cell, knots and mid-cells included.
    """
    m = kin.TABLE_MARGIN_RAD
    lo, hi = kin.q_lower[i], kin.q_upper[i]
    q_first, q_last = kin.table_limits(i)
    assert q_first <= lo - m and q_last >= hi + m      # the packaged linkage assembles there
    h = (hi - lo) / (kin.TABLE_POINTS - 1)
    qs = np.concatenate([np.linspace(lo - m, hi + m, 25 * kin.TABLE_POINTS),
                         lo + h * np.arange(kin.TABLE_POINTS - 1) + 0.5 * h])   # mid-cells
    err_l = err_j = 0.0
    for q in qs.tolist():
        l_fast, j_fast = kin.length_and_arm(i, q)
        l_exact, j_exact = kin.length_and_arm_exact(i, q)
        err_l = max(err_l, abs(l_fast - l_exact))
        err_j = max(err_j, abs(j_fast - j_exact))
    assert err_l < TABLE_LENGTH_ERROR_M
    assert err_j < TABLE_ARM_ERROR_M_PER_RAD
    # the knots are exact (to the rounding of t there), and the bound is not vacuous
    np.testing.assert_allclose(kin.length_and_arm(i, float(lo)),
                               kin.length_and_arm_exact(i, float(lo)), rtol=1e-14, atol=0)
    assert err_j > 0.0


@pytest.mark.parametrize('i', [0, 1, 2])
def test_exact_pair_equals_the_single_formulas(kin: CylinderKinematics, i: int) -> None:
    length = (kin.length_1, kin.length_2, kin.length_3)[i]
    arm = (kin.moment_arm_1, kin.moment_arm_2, kin.moment_arm_3)[i]
    for q in np.linspace(kin.q_lower[i], kin.q_upper[i], 11).tolist():
        assert kin.length_and_arm_exact(i, q) == (length(q), arm(q))


@pytest.mark.parametrize('i', [0, 1, 2])
def test_tables_extrapolate_linearly_past_the_margin(kin: CylinderKinematics, i: int) -> None:
    """Beyond the table the length continues along its end tangent, the arm held."""
    q_first, q_last = kin.table_limits(i)
    for end, direction in ((q_first, -1.0), (q_last, +1.0)):
        l_end, j_end = kin.length_and_arm(i, end)
        for d in (1e-3, 0.1, 0.5):
            q_out = float(end + direction * d)
            l_out, j_out = kin.length_and_arm(i, q_out)
            assert j_out == pytest.approx(j_end, abs=1e-14)
            assert l_out == pytest.approx(l_end + j_end * (q_out - end), abs=1e-12)
        # continuous at the table's end, and close to the exact curve a little past it
        l_exact, _ = kin.length_and_arm_exact(i, float(end + direction * 1e-3))
        assert kin.length_and_arm(i, float(end + direction * 1e-3))[0] == pytest.approx(
            l_exact, abs=1e-6)


def test_vector_fast_forms_equal_the_exact_ones(kin: CylinderKinematics) -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        q = rng.uniform(kin.q_lower - 0.05, kin.q_upper + 0.05)
        np.testing.assert_allclose(kin.lengths_fast(q), kin.lengths(q), rtol=0,
                                   atol=TABLE_LENGTH_ERROR_M)
        np.testing.assert_allclose(kin.strokes_fast(q), kin.strokes(q), rtol=0,
                                   atol=TABLE_LENGTH_ERROR_M)
        np.testing.assert_allclose(kin.moment_arms_fast(q), kin.moment_arms(q), rtol=0,
                                   atol=TABLE_ARM_ERROR_M_PER_RAD)
        y, J = kin.strokes_and_arms_fast(q)
        np.testing.assert_array_equal(y, kin.strokes_fast(q))
        np.testing.assert_array_equal(J, kin.moment_arms_fast(q))
        assert kin.moment_arms_fast(list(q)).tolist() == kin.moment_arms_fast(q).tolist()


def test_fast_inversion_equals_the_exact_one(kin: CylinderKinematics) -> None:
    rng = np.random.default_rng(5)
    for _ in range(500):
        q = rng.uniform(kin.q_lower, kin.q_upper)
        y = kin.strokes(q)
        np.testing.assert_allclose(kin.angles_from_strokes_fast(y), q, rtol=0,
                                   atol=TABLE_ANGLE_ERROR_RAD)
        np.testing.assert_allclose(kin.angles_from_strokes(y), q, rtol=0, atol=1e-13)
    # the ends of the range and readings past the end stops are clipped alike
    for y in ([0.0, 0.0, 0.0], list(kin.stroke_max_m), [-0.01, 10.0, -1.0], [10.0, -1.0, 0.3]):
        np.testing.assert_allclose(kin.angles_from_strokes_fast(np.array(y)),
                                   kin.angles_from_strokes(np.array(y)), rtol=0,
                                   atol=TABLE_ANGLE_ERROR_RAD)
        q = kin.angles_from_strokes_fast(np.array(y))
        assert np.all(q >= kin.q_lower) and np.all(q <= kin.q_upper)


def test_tables_are_shared_by_instances_of_one_machine() -> None:
    a, b = CylinderKinematics(load_machine()), CylinderKinematics(load_machine())
    assert a.evaluators()[2] is b.evaluators()[2]
    assert a.evaluators(exact=True)[2] is not b.evaluators(exact=True)[2]


# ------------------------------------------------------------------ rigid body
def test_planar_tip_and_scalar_calls_equal_pinocchio() -> None:
    rigid = RigidBodyModel()
    tip_x, aba = rigid.tip_x_function(), rigid.forward_dynamics_function()
    rng = np.random.default_rng(6)
    for _ in range(200):
        q, v = rng.uniform(-3.0, 3.0, 3), rng.uniform(-2.0, 2.0, 3)
        tau = rng.uniform(-5e3, 5e3, 3)
        np.testing.assert_allclose(rigid.tip_xz(*q.tolist()), rigid.tip_position(q), rtol=0,
                                   atol=1e-12)
        assert tip_x(*q.tolist()) == rigid.tip_xz(*q.tolist())[0]
        np.testing.assert_allclose(rigid.forward_dynamics_scalars(*q, *v, *tau),
                                   rigid.forward_dynamics(q, v, tau), rtol=1e-13, atol=1e-10)
        assert aba(*q, *v, *tau) == rigid.forward_dynamics_scalars(*q, *v, *tau)
        M, b = rigid.mass_matrix_and_bias_scalars(tuple(q), tuple(v))
        np.testing.assert_array_equal(np.array(M), rigid.mass_matrix(q))
        np.testing.assert_allclose(b, rigid.nonlinear_effects(q, v), rtol=1e-14, atol=1e-10)


# ------------------------------------------------------------------ plant
def eventful_plant(tabulated: bool) -> ExcavatorPlant:
    """Return a plant whose scenario has events inside steps.

    A torque step that starts and ends inside steps, a tip- and a time-triggered payload, the
    latter inside a step.
    """
    scenario = Scenario(torque_steps=[TorqueStep(0.0123, (1000.0, 400.0, 60.0), 0.5)],
                        payloads=[PayloadEvent(30.0, tip_x_below_m=2.0),
                                  PayloadEvent(20.0, t_s=0.3333,
                                               position_in_bucket_m=(0.25, 0.0))])
    return ExcavatorPlant(scenario=scenario,
                          settings=PlantSettings(tabulated_kinematics=tabulated))


@pytest.mark.parametrize('tabulated', [False, True])
def test_fast_step_equals_the_reference_step(tabulated: bool) -> None:
    """From the same state, step() and the plain _reference_step agree to rounding.

    In free motion, through the events, and with the joints slammed into their stops (there the 3x3
    solve differs from LAPACK's in the last bits).
    """
    fast, ref = eventful_plant(tabulated), eventful_plant(tabulated)
    x = fast.equilibrium(Q0)
    lo, hi = fast.kin.q_lower, fast.kin.q_upper
    on_stop = 0
    for k in range(250):
        t = 0.01 * k
        u = moving_command(t) if k < 100 else np.full(3, 10.0 * (-1.0) ** (k // 50))
        xf = fast.step(t, x, u, 0.01)
        xr = ref._reference_step(t, x, u, 0.01)
        np.testing.assert_allclose(xf[0:3], xr[0:3], rtol=0, atol=1e-14)
        np.testing.assert_allclose(xf[3:6], xr[3:6], rtol=0, atol=1e-10)
        np.testing.assert_allclose(xf[6:15], xr[6:15], rtol=1e-12, atol=1e-9)
        assert fast.rigid.payload_kg == ref.rigid.payload_kg
        np.testing.assert_array_equal(fast.last_external_torque, ref.last_external_torque)
        on_stop += bool(np.any(xf[0:3] < lo) or np.any(xf[0:3] > hi))
        x = xf
    assert on_stop > 20                          # the stop branch was exercised
    assert fast.rigid.payload_kg == pytest.approx(50.0)


def test_tabulated_plant_equals_exact_plant_after_1s_of_motion() -> None:
    tab, exact = eventful_plant(True), eventful_plant(False)
    xt, xe = tab.equilibrium(Q0), exact.equilibrium(Q0)
    np.testing.assert_allclose(xt, xe, rtol=1e-11, atol=1e-12)
    for k in range(100):
        t = 0.01 * k
        xt = tab.step(t, xt, moving_command(t), 0.01)
        xe = exact.step(t, xe, moving_command(t), 0.01)
    assert np.abs(xt[0:3] - Q0).max() > 0.2                 # it did move
    np.testing.assert_allclose(xt[0:3], xe[0:3], rtol=0, atol=1e-10)     # rad
    np.testing.assert_allclose(xt[3:6], xe[3:6], rtol=0, atol=1e-9)      # rad/s
    np.testing.assert_allclose(xt[6:12], xe[6:12], rtol=1e-10, atol=1e-3)  # Pa
    np.testing.assert_allclose(xt[12:15], xe[12:15], rtol=0, atol=1e-12)   # V


def test_torque_step_inside_a_step_acts_from_its_substep() -> None:
    """A torque step starting at t = 15.5 ms is felt by the substeps from 16 ms on.

    In a 10 ms step from 10 ms: the same as a step() per substep.
    """
    def run(dt: float) -> np.ndarray:
        plant = ExcavatorPlant(
            scenario=Scenario(torque_steps=[TorqueStep(0.0155, (4000.0, 0.0, 0.0))]))
        x = plant.equilibrium(Q0)
        n = int(round(0.03 / dt))
        for k in range(n):
            x = plant.step(k * dt, x, np.zeros(3), dt)
        return x
    np.testing.assert_allclose(run(0.01), run(0.001), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------ sensors
def test_sensor_sample_equals_exact_inversion_and_normal_draws(kin: CylinderKinematics) -> None:
    """Strokes are the exact ones plus clipped noise; q is the exact inversion of them.

    The noise: clip(normal(0, bound / 3), +-bound) from the same generator (strokes first, then
    pressures).
    """
    plant = ExcavatorPlant()
    settings = SensorSettings()
    sensors = Sensors(plant.kin, settings, np.random.default_rng(9))
    twin = np.random.default_rng(9)
    rng = np.random.default_rng(10)
    for k in range(300):
        x = plant.equilibrium(Q0)
        x[0:3] = rng.uniform(kin.q_lower, kin.q_upper)
        m = sensors.sample(0.005 * k, x)
        by, bp = settings.stroke_noise_m, settings.pressure_noise_Pa
        y = kin.strokes(x[0:3]) + np.clip(twin.normal(0.0, by / 3.0, 3), -by, by)
        p = x[6:12] + np.clip(twin.normal(0.0, bp / 3.0, 6), -bp, bp)
        np.testing.assert_allclose(m.strokes, y, rtol=0, atol=TABLE_LENGTH_ERROR_M)
        np.testing.assert_array_equal(m.pressures, p)
        np.testing.assert_allclose(m.q, kin.angles_from_strokes(m.strokes), rtol=0,
                                   atol=TABLE_ANGLE_ERROR_RAD)
    quiet = Sensors(plant.kin, SensorSettings(noise=False))
    x = plant.equilibrium(Q0)
    m = quiet.sample(0.0, x)
    np.testing.assert_allclose(m.q, Q0, rtol=0, atol=TABLE_ANGLE_ERROR_RAD)
    np.testing.assert_array_equal(m.pressures, x[6:12])
