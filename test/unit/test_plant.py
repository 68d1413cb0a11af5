# SPDX-License-Identifier: Apache-2.0
"""Physical behaviour of the plant simulator core."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from exca_funnel_control.evaluation.cli import main as exca_eval
from exca_funnel_control.model.params import PlantDeviation
from exca_plant_sim.effects import PlantEffects
from exca_plant_sim.openloop import run_open_loop
from exca_plant_sim.plant import ExcavatorPlant, PlantSettings
from exca_plant_sim.scenario import PayloadEvent, Scenario, TorqueStep

Q0 = np.array([0.3, -1.2, -1.0])          # a pose inside the leveling range (rad)
# a port relief lets pressure rise this far past its setting
RELIEF_OVERRIDE_PA = 0.5e6
TANK_UNDERSHOOT_PA = 0.1e6                # make-up check valves open this far below tank


@pytest.fixture(scope='module')
def plant() -> ExcavatorPlant:
    return ExcavatorPlant()


def simulate(plant: ExcavatorPlant, x: np.ndarray, u, duration: float, dt: float = 0.01,
             t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Run and return the final state and the whole pressure history (Pa)."""
    n = int(round(duration / dt))
    pressures = np.empty((n, 6))
    for k in range(n):
        uk = u(t0 + k * dt) if callable(u) else u
        x = plant.step(t0 + k * dt, x, np.asarray(uk, dtype=float), dt)
        pressures[k] = x[6:12]
    return x, pressures


def test_equilibrium_balances_gravity(plant: ExcavatorPlant) -> None:
    x = plant.equilibrium(Q0)
    dx = plant.derivatives(0.0, x, np.zeros(3))
    np.testing.assert_allclose(dx[3:6], 0.0, atol=1e-6)       # no acceleration at rest
    assert np.all(x[6:12] >= plant.machine.hydraulics.p_tank_Pa)


def test_holds_with_valves_centred_drift_from_leakage_only(plant: ExcavatorPlant) -> None:
    """0 V for 10 s: the worn-cylinder leakage lets the arm sink by well under 1 deg.

    Leakage 1e-13 m^3/(s Pa); the bound is the 1 deg per 10 s of docs/model.md; without leakage it
    does not move.
    """
    x, _ = simulate(plant, plant.equilibrium(Q0), np.zeros(3), 10.0)
    drift_deg = np.degrees(np.abs(x[:3] - Q0))
    assert np.all(drift_deg < 1.0), drift_deg
    assert drift_deg.max() > 0.05                              # leakage does act
    tight = ExcavatorPlant(deviation=PlantDeviation(leakage_scale=0.0))
    x, _ = simulate(tight, tight.equilibrium(Q0), np.zeros(3), 10.0)
    assert np.degrees(np.abs(x[:3] - Q0)).max() < 0.01


@pytest.mark.parametrize('joint, sign_of_motion', [(0, +1), (1, -1), (2, -1)])
@pytest.mark.parametrize('volts', [+2.0, -2.0])
def test_valve_polarity(plant: ExcavatorPlant, joint: int, sign_of_motion: int,
                        volts: float) -> None:
    """+V extends the cylinder, -V the opposite; the other joints barely move.

    Extending raises the boom (q1 up), crowds the arm and curls the bucket (q2, q3 down).
    """
    u = np.zeros(3)
    u[joint] = volts
    x, _ = simulate(plant, plant.equilibrium(Q0), u, 0.5)
    dq = x[:3] - Q0
    assert np.sign(dq[joint]) == sign_of_motion * np.sign(volts)
    assert abs(dq[joint]) > math.radians(5.0)
    others = [k for k in range(3) if k != joint]
    assert np.all(np.abs(dq[others]) < 0.2 * abs(dq[joint]))


def test_slammed_valves_and_end_stops_keep_pressures_bounded() -> None:
    plant = ExcavatorPlant()
    h = plant.machine.hydraulics

    def bang(t: float) -> np.ndarray:   # +-10 V, flipping every 0.35 s, joints out of phase
        return 10.0 * np.sign(np.sin(2 * math.pi * t / 0.7 + np.array([0.0, 1.0, 2.0])))
    x, p = simulate(plant, plant.equilibrium(Q0), bang, 4.0)
    x, p2 = simulate(plant, x, np.array([10.0, 10.0, 10.0]), 2.0, t0=4.0)   # driven into the stops
    x, p3 = simulate(plant, x, np.array([-10.0, -10.0, -10.0]), 3.0, t0=6.0)
    allp = np.vstack([p, p2, p3])
    assert np.all(np.isfinite(allp)) and np.all(np.isfinite(x))
    assert allp.min() >= h.p_tank_Pa - TANK_UNDERSHOOT_PA
    assert allp.max() <= h.p_relief_Pa + RELIEF_OVERRIDE_PA
    # -10 V for 3 s ends every cylinder on its retracted stop: boom down, arm out, bucket open
    lo, hi = plant.kin.q_lower, plant.kin.q_upper
    np.testing.assert_allclose(x[:3], [lo[0], hi[1], hi[2]], atol=math.radians(0.5))


def test_non_finite_command_is_treated_as_zero(plant: ExcavatorPlant) -> None:
    x0 = plant.equilibrium(Q0)
    a = plant.step(0.0, x0, np.array([np.nan, np.inf, -np.inf]), 0.01)
    b = plant.step(0.0, x0, np.zeros(3), 0.01)
    np.testing.assert_allclose(a, b)
    np.testing.assert_allclose(plant.saturate(np.array([25.0, -25.0, 3.0])), [10.0, -10.0, 3.0])


#: the plant effects derivatives() holds (no state outside x): the effects loop's laws
STATIC_EFFECTS = PlantEffects(rod_edge_ratio=1.0, edge_gain_PA=(1.2, 0.8, 1.0),
                              edge_gain_AT=(0.8, 1.2, 0.9), edge_gain_PB=(1.1, 0.9, 1.25),
                              deadband_asymmetry=(0.3, -0.3, 0.0), flow_max_lpm=(40.0, 8.0, 40.0),
                              air_fraction=0.01, spool_tau_s=(0.02, 0.01, 0.015),
                              hose_volume_m3=(1e-4, 2e-4, 1e-4))


@pytest.mark.parametrize('effects', [None, STATIC_EFFECTS], ids=['model', 'effects'])
def test_step_converges_to_rk4_of_derivatives(effects: PlantEffects | None) -> None:
    """The substepped scheme against a fine RK4 of derivatives(), over 0.3 s of motion.

    Also (0.1 s) with the plant effects that derivatives() holds (the effects loop).
    """
    plant = ExcavatorPlant(effects=effects)
    u = np.array([1.5, -1.0, 2.0])
    x0 = plant.equilibrium(Q0)
    xr = x0.copy()
    h = 5.0e-5                      # RK4 at 20 kHz: its error (h^4) is far below 1 kHz substeps
    duration = 0.3 if effects is None else 0.1     # the effects' run kept short (RK4 cost)
    for k in range(int(round(duration / h))):
        t = k * h
        k1 = plant.derivatives(t, xr, u)
        k2 = plant.derivatives(t + h / 2, xr + h / 2 * k1, u)
        k3 = plant.derivatives(t + h / 2, xr + h / 2 * k2, u)
        k4 = plant.derivatives(t + h, xr + h * k3, u)
        xr = xr + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    errors = []
    for substep in (1e-3, 2.5e-4):
        p = ExcavatorPlant(settings=PlantSettings(substep_s=substep), effects=effects)
        x, _ = simulate(p, x0, u, duration)
        errors.append(np.abs(x[:3] - xr[:3]).max())
    assert errors[0] < math.radians(0.2)          # 1 kHz: within 0.2 deg after 0.3 s
    assert errors[1] < 0.5 * errors[0]            # and it converges


def test_torque_step_and_payload_events() -> None:
    scenario = Scenario(torque_steps=[TorqueStep(0.2, (2000.0, 0.0, 0.0))],
                        payloads=[PayloadEvent(30.0, t_s=0.1)])
    plant = ExcavatorPlant(scenario=scenario)
    x, _ = simulate(plant, plant.equilibrium(Q0), np.zeros(3), 0.5)
    assert plant.rigid.payload_kg == pytest.approx(30.0)
    np.testing.assert_allclose(plant.last_external_torque, [2000.0, 0.0, 0.0])
    free = ExcavatorPlant()
    x_free, _ = simulate(free, free.equilibrium(Q0), np.zeros(3), 0.5)
    # the closed valves make the cylinder a stiff oil spring: 2 kN m more on the boom
    # compresses it by about 10 kN / 6e6 N/m = 1.7 mm, i.e. roughly 0.3..0.6 deg
    sink_deg = math.degrees(x_free[0] - x[0])
    assert 0.1 < sink_deg < 1.0
    # the sandbag adds gravity torque on the bucket and the bucket yields that way
    dG = ExcavatorPlant().rigid
    g_free = dG.gravity(Q0)[2]
    dG.set_payload(30.0)
    assert np.sign(x[2] - x_free[2]) == -np.sign(dG.gravity(Q0)[2] - g_free)
    plant.reset()
    assert plant.rigid.payload_kg == 0.0


def test_payload_triggered_by_tip_position() -> None:
    scenario = Scenario(payloads=[PayloadEvent(30.0, tip_x_below_m=10.0)])
    plant = ExcavatorPlant(scenario=scenario)
    plant.step(0.0, plant.equilibrium(Q0), np.zeros(3), 0.01)
    assert plant.rigid.payload_kg == pytest.approx(30.0)


def test_deviation_changes_the_plant() -> None:
    nominal = ExcavatorPlant()
    heavy = ExcavatorPlant(deviation=PlantDeviation(mass_scale=(1.2, 1.2, 1.2)))
    assert heavy.rigid.gravity(Q0)[0] == pytest.approx(1.2 * nominal.rigid.gravity(Q0)[0])
    with pytest.raises(ValueError, match='beta_e_scale'):
        PlantDeviation(beta_e_scale=0.0)


def test_open_loop_is_deterministic_for_a_seed() -> None:
    a = run_open_loop(Q0, np.array([0.5, 0.0, -0.5]), 0.5, seed=7)
    b = run_open_loop(Q0, np.array([0.5, 0.0, -0.5]), 0.5, seed=7)
    c = run_open_loop(Q0, np.array([0.5, 0.0, -0.5]), 0.5, seed=8)
    assert a == b
    assert a['q_measured'] != c['q_measured']
    assert a['q'] == c['q']                       # noise is on the sensors only


def test_sensor_noise_is_bounded_and_of_the_stated_size() -> None:
    d = run_open_loop(Q0, np.zeros(3), 2.0, seed=1)
    plant = ExcavatorPlant()
    y_true = np.array([plant.kin.strokes(np.array(q)) for q in d['q']])
    y_meas = np.array([plant.kin.strokes(np.array(q)) for q in d['q_measured']])
    err = y_meas - y_true
    assert np.abs(err).max() <= 0.5e-3 + 1e-9            # +-0.5 mm bound
    assert 0.12e-3 < err.std() < 0.22e-3                  # sigma = 0.167 mm (3-sigma reading)


def test_open_loop_cli_writes_the_documented_json(tmp_path) -> None:
    out = tmp_path / 'ol.json'
    rc = exca_eval(['open-loop', '--q0', '0.3', '-1.2', '-1.0', '--volts', '1', '0', '0',
                    '--duration', '0.5', '--seed', '3', '--json', str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data) == {'t', 'q', 'qd', 'q_measured', 'pressures_Pa', 'volts'}
    assert len(data['t']) == 101                          # 200 Hz for 0.5 s, both ends
    assert data['t'][1] == pytest.approx(0.005)
    assert len(data['pressures_Pa'][0]) == 6 and data['volts'][0] == [1.0, 0.0, 0.0]
    assert data['q'][-1][0] > data['q'][0][0]             # +1 V on the boom raises it


def test_open_loop_cli_rejects_bad_input(tmp_path, capsys) -> None:
    rc = exca_eval(['open-loop', '--q0', '5', '-1.2', '-1.0', '--volts', '0', '0', '0',
                    '--duration', '0.1', '--json', str(tmp_path / 'x.json')])
    assert rc == 2
    assert 'q0' in capsys.readouterr().err
