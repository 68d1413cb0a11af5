# SPDX-License-Identifier: Apache-2.0
"""Plant effects (exca_plant_sim.effects).

Off by default, each one acting as stated, the fast effects loop held to its reference, the
bridge's hold, the sensors' installation errors and the corner plants' file.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from exca_funnel_control.model.hydraulics import valve_flows
from exca_plant_sim.bridge import BridgeSettings, CommandHold
from exca_plant_sim.corners import load_plant, load_plants, plant_names
from exca_plant_sim.effects import (
    bulk_modulus,
    LPM,
    lugre_step,
    P_ATM_PA,
    PlantEffects,
    second_order_transition,
    spool_step,
    valve_flows_asym,
)
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.sensors import Sensors, SensorSettings

Q0 = np.array([0.3, -1.2, -1.0])

#: every effect on at once (the parity test's plant)
ALL_ON = PlantEffects(
    rod_edge_ratio=1.0, edge_gain_PA=(0.8, 1.2, 1.0), edge_gain_AT=(1.2, 0.8, 1.1),
    edge_gain_BT=(1.1, 0.9, 1.0), edge_gain_PB=(0.9, 1.1, 1.0),
    deadband_asymmetry=(0.3, -0.2, 0.0), deadband_scale=(1.0, 2.0, 0.5),
    flow_max_lpm=(60.0, 40.0, 40.0), spool_tau_s=(0.02, 0.025, 0.015),
    spool_model='second_order', spool_wn_hz=12.0, spool_rate_V_per_s=200.0,
    friction_law='lugre', coulomb_scale=2.0, air_fraction=0.01,
    hose_volume_m3=(2e-4, 2e-4, 1e-4), pump_flow_lpm=40.0,
    com_shift_x_m=(0.1, 0.05, 0.02), com_shift_z_m=(0.02, -0.02, 0.01))


def moving_command(t: float) -> np.ndarray:
    return np.array([2.0 * math.sin(3.0 * t), -3.0 * math.sin(2.0 * t + 1.0),
                     4.0 * math.sin(2.5 * t + 2.0)])


def run(plant: ExcavatorPlant, seconds: float, u=moving_command) -> np.ndarray:
    x = plant.equilibrium(Q0)
    for k in range(int(round(seconds / 0.01))):
        x = plant.step(0.01 * k, x, u(0.01 * k), 0.01)
    return x


# ------------------------------------------------------------------ defaults and paths
def test_default_effects_leave_the_plant_as_it_was() -> None:
    fx = PlantEffects()
    assert not fx.needs_effects_loop and fx.changed() == {}
    a, b = ExcavatorPlant(), ExcavatorPlant(effects=PlantEffects())
    assert np.array_equal(run(a, 0.5), run(b, 0.5))


def test_effects_loop_equals_its_reference_with_every_effect_on() -> None:
    fast, ref = ExcavatorPlant(effects=ALL_ON), ExcavatorPlant(effects=ALL_ON)
    assert fast._fx_loop
    x = fast.equilibrium(Q0)
    ref.equilibrium(Q0)
    worst = 0.0
    for k in range(150):
        t = 0.01 * k
        xr = ref._reference_step(t, x, moving_command(t), 0.01)
        x = fast.step(t, x, moving_command(t), 0.01)
        worst = max(worst, float(np.max(np.abs(x - xr) / (1.0 + np.abs(xr)))),
                    max(abs(a - b) / (1.0 + abs(b)) for a, b in zip(fast.aux, ref.aux)))
        ref.aux = list(fast.aux)
    assert worst < 1e-12
    assert np.all(np.isfinite(x)) and 0.0 < fast.aux[6] < 17e6      # the supply moved
    assert max(abs(z) for z in fast.aux[3:6]) > 0.0                  # bristles deflected


ONE_AT_A_TIME = [
    PlantEffects(edge_gain_BT=(1.2, 0.8, 1.0)),
    PlantEffects(deadband_asymmetry=(0.5, -0.5, 0.2)),
    PlantEffects(flow_max_lpm=(10.0, 10.0, 10.0)),
    PlantEffects(spool_model='second_order', spool_wn_hz=8.0, spool_zeta=0.3),
    PlantEffects(spool_rate_V_per_s=50.0),
    PlantEffects(friction_law='lugre'),
    PlantEffects(air_fraction=0.02, polytropic_n=1.0),
    PlantEffects(pump_flow_lpm=15.0),
]


@pytest.mark.parametrize('fx', ONE_AT_A_TIME, ids=lambda fx: next(iter(fx.changed())))
def test_each_effect_alone_equals_its_reference_also_on_the_stops(fx: PlantEffects) -> None:
    """Each effect alone (the loop's other branches), under a moving command.

    Then with every cylinder driven into its stop (the implicit stop step of the effects loop).
    """
    fast, ref = ExcavatorPlant(effects=fx), ExcavatorPlant(effects=fx)
    assert fast._fx_loop
    x = fast.equilibrium(Q0)
    ref.equilibrium(Q0)
    worst, on_stop, left = 0.0, False, 20
    for k in range(300):
        t = 0.01 * k
        u = moving_command(t) if k < 40 else np.array([-10.0, 10.0, -10.0])
        xr = ref._reference_step(t, x, u, 0.01)
        x = fast.step(t, x, u, 0.01)
        worst = max(worst, float(np.max(np.abs(x - xr) / (1.0 + np.abs(xr)))))
        ref.aux = list(fast.aux)
        on_stop = on_stop or bool(np.any(x[0:3] < fast.kin.q_lower) or
                                  np.any(x[0:3] > fast.kin.q_upper))
        left -= on_stop
        if left == 0:                        # 20 steps (200 substeps) on a stop suffice
            break
    assert worst < 1e-12 and on_stop


def test_plant_edge_ratio_is_the_effects_not_the_machine_files() -> None:
    assert ExcavatorPlant()._rr == 0.5
    assert ExcavatorPlant(effects=PlantEffects(rod_edge_ratio=1.0))._rr == 1.0
    # a symmetric spool moves the arm differently under the same command
    a = run(ExcavatorPlant(), 1.0)
    b = run(ExcavatorPlant(effects=PlantEffects(rod_edge_ratio=1.0)), 1.0)
    assert abs(a[1] - b[1]) > 1e-3


# ------------------------------------------------------------------ the laws
def test_symmetric_asymmetric_valve_equals_the_model_valve() -> None:
    g, rr, d = 6.7e-8, 0.5, 0.1
    for xv in (-3.0, -0.05, 0.0, 0.05, 0.3, 7.0):
        for p1, p2 in ((5e6, 2e6), (15.9e6, 0.35e6), (0.1e6, 12e6)):
            want = valve_flows(max(xv - d, 0.0) if xv > 0 else min(xv + d, 0.0), p1, p2,
                               16e6, 0.3e6, g, rr)
            got = valve_flows_asym(xv, p1, p2, 16e6, 0.3e6, g, g * rr, g, g * rr, d, d, 0.0)
            np.testing.assert_allclose(got[0:4], want, rtol=1e-14, atol=0.0)


def test_edge_gains_deadband_asymmetry_and_rated_flow() -> None:
    g = 6.7e-8
    # u > 0 uses P->A and B->T, u < 0 A->T and P->B
    q_pos = valve_flows_asym(2.0, 5e6, 2e6, 16e6, 0.3e6, 2 * g, 3 * g, 5 * g, 7 * g, 0, 0, 0)
    q_ref = valve_flows_asym(2.0, 5e6, 2e6, 16e6, 0.3e6, g, g, g, g, 0, 0, 0)
    assert q_pos[0] == pytest.approx(2 * q_ref[0]) and q_pos[1] == pytest.approx(3 * q_ref[1])
    q_neg = valve_flows_asym(-2.0, 5e6, 2e6, 16e6, 0.3e6, 2 * g, 3 * g, 5 * g, 7 * g, 0, 0, 0)
    q_nref = valve_flows_asym(-2.0, 5e6, 2e6, 16e6, 0.3e6, g, g, g, g, 0, 0, 0)
    assert q_neg[0] == pytest.approx(5 * q_nref[0]) and q_neg[1] == pytest.approx(7 * q_nref[1])
    # supply draw: P->A for u > 0, P->B (= -Q2) for u < 0
    assert q_pos[4] == q_pos[0] > 0.0 and q_neg[4] == -q_neg[1] > 0.0
    # deadband 0.3 V on extend, 0.1 V on retract
    assert valve_flows_asym(0.25, 5e6, 2e6, 16e6, 0.3e6, g, g, g, g, 0.3, 0.1, 0)[0] == 0.0
    assert valve_flows_asym(-0.25, 5e6, 2e6, 16e6, 0.3e6, g, g, g, g, 0.3, 0.1, 0)[0] < 0.0
    # rated flow: 10 V at 11 MPa drop would pass 6.7e-7 * 3317 = 133 L/min; limit 30 L/min
    q = valve_flows_asym(10.0, 5e6, 2e6, 16e6, 0.3e6, g, g, g, g, 0, 0, 30 * LPM)
    assert q[0] == pytest.approx(30 * LPM) and q[2] == 0.0


def test_air_bulk_modulus_hand_values() -> None:
    beta0 = 7.0e8
    assert bulk_modulus(1e6, beta0, 0.0, 1.4) == beta0
    # 1 % air, isothermal, at 1 atm: r = 0.01, beta = beta0 1.01 / (1 + 0.01 beta0 / p0)
    want = beta0 * 1.01 / (1.0 + 0.01 * beta0 / P_ATM_PA)
    assert bulk_modulus(P_ATM_PA, beta0, 0.01, 1.0) == pytest.approx(want, rel=1e-12)
    # softer at low pressure, close to beta0 at the supply pressure
    assert bulk_modulus(0.5e6, beta0, 0.01, 1.4) < 0.5 * beta0
    assert bulk_modulus(16e6, beta0, 0.01, 1.4) > 0.95 * beta0


def test_second_order_spool_transition_and_rate_limit() -> None:
    wn, zeta, h = 2 * math.pi * 10.0, 0.6, 1e-3
    phi = second_order_transition(wn, zeta, h)
    # against many tiny explicit steps of the ODE
    e, w = 1.0, 0.0
    for _ in range(10000):
        e, w = e + 1e-7 * w, w + 1e-7 * (-wn * wn * e - 2 * zeta * wn * w)
    assert phi[0] == pytest.approx(e, rel=1e-5) and phi[2] == pytest.approx(w, rel=1e-4)
    # a step settles to the command; the rate limit caps the speed
    xv, w = 0.0, 0.0
    for _ in range(2000):
        xv, w = spool_step(xv, w, 5.0, h, 0.0, phi, 0.0)
    assert xv == pytest.approx(5.0, abs=1e-6)
    x1, _ = spool_step(0.0, 0.0, 5.0, h, math.exp(-h / 0.01), None, 100.0)
    assert x1 == pytest.approx(0.1)                      # 100 V/s x 1 ms


def test_lugre_sticks_below_breakaway_and_slides_at_the_coulomb_level() -> None:
    fc, fs, vs, presl = 100.0, 150.0, 0.02, 1e-3
    sigma0 = fc / presl
    z, tf = 0.0, 0.0
    for _ in range(5000):                      # steady sliding at 0.5 rad/s
        z, tf = lugre_step(z, 0.5, 1e-3, fc, fs, vs, sigma0, 0.0, 15.0)
    assert tf == pytest.approx(fc + 15.0 * 0.5, rel=1e-6)
    # creeping far below the Stribeck speed the bristles hold up to the breakaway level
    z, peak = 0.0, 0.0
    for _ in range(3000):
        z, tf = lugre_step(z, 0.002, 1e-3, fc, fs, vs, sigma0, 0.0, 0.0)
        peak = max(peak, tf)
    assert 1.4 * fc < peak <= fs + 1e-9


def test_heavier_friction_and_softer_plants_change_the_motion() -> None:
    base = run(ExcavatorPlant(), 1.0)
    for fx in (PlantEffects(friction_law='lugre', coulomb_scale=2.0),
               PlantEffects(air_fraction=0.02),
               PlantEffects(pump_flow_lpm=20.0),
               PlantEffects(com_shift_x_m=(0.2, 0.1, 0.05)),
               PlantEffects(spool_tau_s=(0.025, 0.025, 0.025))):
        assert np.max(np.abs(run(ExcavatorPlant(effects=fx), 1.0)[0:3] - base[0:3])) > 1e-4, fx


def test_pump_limited_supply_drops_under_demand_and_recovers() -> None:
    plant = ExcavatorPlant(effects=PlantEffects(pump_flow_lpm=20.0))
    x = plant.equilibrium(Q0)
    for k in range(30):                                   # all three valves wide open
        x = plant.step(0.01 * k, x, np.array([6.0, -6.0, 6.0]), 0.01)
    assert plant.aux[6] < 14e6
    for k in range(30, 130):                              # valves closed: back to supply
        x = plant.step(0.01 * k, x, np.zeros(3), 0.01)
    assert plant.aux[6] == pytest.approx(16e6, abs=0.3e6)


def test_effects_reject_bad_values_naming_the_field() -> None:
    for kwargs, field in (({'rod_edge_ratio': 1.5}, 'rod_edge_ratio'),
                          ({'edge_gain_PA': (1.0, 0.0, 1.0)}, 'edge_gain_PA'),
                          ({'spool_model': 'third'}, 'spool_model'),
                          ({'friction_law': 'coulomb'}, 'friction_law'),
                          ({'air_fraction': -0.1}, 'air_fraction'),
                          ({'spool_tau_s': (0.01, 0.01)}, 'spool_tau_s')):
        with pytest.raises(ValueError, match=field):
            PlantEffects(**kwargs)


# ------------------------------------------------------------------ sensors and bridge
def test_stroke_quantization_and_transducer_errors() -> None:
    plant = ExcavatorPlant()
    x = plant.equilibrium(Q0)
    s = Sensors(plant.kin, SensorSettings(noise=False, stroke_resolution_m=5e-5,
                                          pressure_offset_Pa=(1e5, 0, 0, 0, 0, -1e5),
                                          pressure_gain=(1.0, 1.02, 1, 1, 1, 1)))
    m = s.sample(0.0, x)
    steps = m.strokes / 5e-5
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    exact = Sensors(plant.kin, SensorSettings(noise=False)).sample(0.0, x)
    assert np.max(np.abs(m.strokes - exact.strokes)) <= 2.5e-5 + 1e-12
    assert m.pressures[0] == pytest.approx(x[6] + 1e5)
    assert m.pressures[1] == pytest.approx(1.02 * x[7])
    assert m.pressures[5] == pytest.approx(x[11] - 1e5)
    assert m.pressures[2] == x[8]


def test_bridge_holds_commands_one_tick_late() -> None:
    hold = CommandHold(BridgeSettings(rate_hz=100.0, transport_s=0.001))
    got = []
    for k in range(4):
        hold.issue(0.01 * k, np.full(3, float(k + 1)))
        got.append(hold.held(0.01 * k)[0])
    assert got == [0.0, 1.0, 2.0, 3.0]
    now = CommandHold(BridgeSettings(rate_hz=100.0, transport_s=0.0))
    now.issue(0.0, np.ones(3))
    assert now.held(0.0)[0] == 1.0 and now.held(0.005)[0] == 1.0


# ------------------------------------------------------------------ corner plants
def test_every_corner_plant_loads_and_runs_a_moment() -> None:
    plants = load_plants()
    assert {'nominal', 'symmetric_valve', 'bridge_100hz', 'emulator', 'emulator_hard',
            'worst_stability', 'worst_tracking'} <= set(plants)
    assert plant_names()[0] == 'nominal'
    for name, spec in plants.items():
        assert spec.description, name
        if spec.bridge is not None:
            assert spec.sensors.rate_hz == spec.bridge.rate_hz
        plant = ExcavatorPlant(deviation=spec.deviation, effects=spec.effects)
        x = run(plant, 0.05)
        assert np.all(np.isfinite(x)), name
    emu = load_plant('emulator')
    assert emu.effects.rod_edge_ratio == 1.0 and emu.sensors.stroke_resolution_m == 5e-5
    with pytest.raises(ValueError, match='must be one of'):
        load_plant('no_such_plant')


def test_hydraulic_modes_are_the_frequencies_the_arm_rings_at() -> None:
    """Valves closed, no friction or leakage.

    Each mode shape, given as a small velocity, rings at its predicted frequency (within 1 %);
    softer oil lowers the one-joint frequencies by exactly sqrt(0.6).
    """
    from exca_funnel_control.model.params import PlantDeviation
    from exca_funnel_control.reference.leveling import LevelingPass
    q0 = LevelingPass().q_start
    plant = ExcavatorPlant(deviation=PlantDeviation(friction_scale=0.0, leakage_scale=0.0))
    x0 = plant.equilibrium(q0)
    w, shapes = plant.hydraulic_modes(x0)
    assert np.all(np.diff(w) > 0.0) and 2 * np.pi * 2.0 < w[0] < 2 * np.pi * 10.0
    for m in range(3):
        x = x0.copy()
        x[3:6] = 0.01 * shapes[:, m] / np.max(np.abs(shapes[:, m]))
        j = int(np.argmax(np.abs(shapes[:, m])))
        v = []
        for k in range(1000 if m else 2000):
            x = plant.step(k * 1e-3, x, np.zeros(3), 1e-3)
            v.append(x[3 + j])
        crossings = np.where(np.diff(np.sign(v)) != 0)[0]
        period = 2.0 * np.mean(np.diff(crossings)) * 1e-3
        assert 2 * np.pi / period == pytest.approx(w[m], rel=0.01), m
    soft = ExcavatorPlant(deviation=PlantDeviation(beta_e_scale=0.6))
    np.testing.assert_allclose(soft.hydraulic_frequencies(x0),
                               math.sqrt(0.6) * ExcavatorPlant().hydraulic_frequencies(x0),
                               rtol=1e-12)


def test_a_plant_from_a_file_of_ones_own(tmp_path) -> None:
    f = tmp_path / 'mine.yaml'
    f.write_text('plants:\n  soft_symmetric:\n    description: mine\n'
                 '    deviation: {beta_e_scale: 0.7}\n    effects: {rod_edge_ratio: 1.0}\n'
                 '    bridge: {rate_hz: 50.0}\n', encoding='utf-8')
    spec = load_plant(f'{f}:soft_symmetric')
    assert spec.deviation.beta_e_scale == 0.7 and spec.effects.rod_edge_ratio == 1.0
    assert spec.sensors.rate_hz == 50.0                     # the bridge's rate
    with pytest.raises(ValueError, match='not a file'):
        load_plant(f"{tmp_path / 'none.yaml'}:x")
    f.write_text('plants:\n  bad:\n    effect: {}\n', encoding='utf-8')
    with pytest.raises(ValueError, match='unknown key'):
        load_plant(f'{f}:bad')
