# SPDX-License-Identifier: Apache-2.0
"""Closed-loop tests: each controller against the plant simulator.

With sensor noise and a plant that is not the controller's model (closed_loop.PLANT_DEVIATION).

One 14 s run per controller and scenario (one leveling pass plus the first stroke of the
next, so both sandbags and the step disturbance are inside), shared by the tests below.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from exca_funnel_control.control.backstepping import C1_F1
from exca_funnel_control.evaluation.closed_loop import (
    evaluate,
    make_scenario,
    scenario_file,
    SCENARIOS,
)
from exca_funnel_control.model.resources import config_path

DURATION_S = 14.0


@functools.lru_cache(maxsize=None)
def run(controller: str, scenario: str) -> tuple[dict, np.ndarray, np.ndarray]:
    record, trace = evaluate(controller, scenario, seed=3, duration_s=DURATION_S)
    err = trace.array('q') - trace.array('q_ref')
    return record, err, trace.array('t')


def test_every_scenario_the_cli_offers_is_a_shipped_file(capsys) -> None:
    from exca_funnel_control.evaluation.cli import main
    with pytest.raises(SystemExit):
        main(['run', '--help'])
    help_text = ' '.join(capsys.readouterr().out.split())
    shipped = sorted(p.stem for p in config_path('scenarios').glob('*.yaml'))
    assert sorted(SCENARIOS) == shipped
    for name in SCENARIOS:
        assert name in help_text
        assert config_path(scenario_file(name)).is_file()
        assert make_scenario(name).name == name
    with pytest.raises(ValueError, match='must be one of'):
        scenario_file('windy')


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_c1_keeps_the_tracking_error_inside_its_funnel(scenario: str) -> None:
    record, err, t = run('C1', scenario)
    F1 = np.array([C1_F1.bound(tt)[0] for tt in t])
    assert np.all(np.abs(err) < F1), f'{scenario}: worst |e1|/F1 = {np.max(np.abs(err) / F1):.3f}'
    assert record['funnel_breaches'] == 0


@pytest.mark.parametrize('plant', ['symmetric_valve', 'emulator', 'late_sensors'])
def test_c1_holds_on_plants_that_are_not_its_model(plant: str) -> None:
    """Corner plants of config/plants/corners.yaml that the controller's model does not describe.

    A symmetric spool (the arm's cap side cavitates as it crowds), the emulator of the independent
    bench (symmetric spool, 100 Hz I/O, softer oil, weaker and slower valve, more friction, 30 kg),
    20 ms of sensor latency. With the gains of before the gain rule C1 diverged on the first two
    within 1-3.3 s (docs/campaign.md).
    """
    record, trace = evaluate('C1', 'step', seed=3, duration_s=DURATION_S, plant=plant)
    assert record['funnel_breaches'] == 0 and trace.breaches == 0, trace.first_breach
    for joint in ('boom', 'arm'):
        assert record['joints'][joint]['max_abs_deg'] < 3.0, (plant, joint)


@pytest.mark.parametrize('plant, arm_max_deg', [('emulator_hard', 3.0), ('worst_stability', 5.0)])
def test_c1_holds_on_the_hardest_corner_plants_under_the_step_load(plant: str,
                                                                   arm_max_deg: float) -> None:
    """The emulator's harder variant and every phase-adding factor at its end together.

    `emulator_hard`: 0.6 x oil, valves 0.75 x and 25 ms, 2 x Coulomb, 1.2 x links, 100 kg,
    an unknown 0.3 V deadband, 100 Hz I/O; `worst_stability`: soft oil with air, heavy,
    valves 1.25 x, a 10 Hz second-order spool, a 100 Hz bridge, 20 ms of latency. C1 stays in
    its funnel under the step load (arm max 2.1 and 3.3 deg; its gain margin on
    `worst_stability` is below 1.25: docs/campaign.md, "Margin"). Without the flow gain and
    the load tare (docs/model.md, deviations 8 and 9) it leaves it on `worst_stability` at
    12.6 s.
    """
    record, trace = evaluate('C1', 'step', seed=3, duration_s=DURATION_S, plant=plant)
    assert record['funnel_breaches'] == 0 and trace.breaches == 0, trace.first_breach
    assert record['joints']['arm']['max_abs_deg'] < arm_max_deg
    assert record['joints']['boom']['max_abs_deg'] < 1.5


@pytest.mark.parametrize('controller', ['C1', 'C2', 'C3', 'PID'])
def test_every_controller_is_stable_and_bounded_on_the_sandbag_run(controller: str) -> None:
    record, err, _ = run(controller, 'sandbag')
    assert np.all(np.isfinite(err))
    assert record['max_abs_voltage_V'] <= 10.0
    for joint in ('boom', 'arm', 'bucket'):
        assert record['joints'][joint]['max_abs_deg'] < 15.0, (controller, joint)


def test_the_step_disturbance_is_rejected_by_c1() -> None:
    """After the step at t = 3 s, C1's boom and arm errors come back within 0.04 rad.

    That is the paper's Fig. 10-11 band; and they stay there.
    """
    _, err, t = run('C1', 'step')
    after = t > 4.0
    assert np.max(np.abs(err[after, :2])) < 0.04
    assert math.isfinite(float(np.max(np.abs(err))))


@pytest.mark.parametrize('plant', [194, 99])
def test_c1_stays_in_its_funnel_on_campaign_plants_with_sensor_latency(plant: int) -> None:
    """Legacy campaign plants 194 (5.1 ms of sensor latency) and 99 (9.7 ms), seed 0.

    C1 follows the first out-stroke inside its funnel, with the samples predicted over their age
    and without; the prediction takes the arm's error down (0.48 against 0.57 deg on 194, 0.69
    against 0.76 on 99).
    """
    from exca_funnel_control.evaluation import campaign

    draw = campaign.draw_plant(0, plant)
    assert draw.latency_s > 0.005

    def run(predict: bool = True) -> dict:
        return campaign.evaluate_plant('C1', draw.deviation(), draw.payload_kg,
                                       draw.sensor_settings(), draw.noise_seed, 4.0,
                                       gains_overrides=None if predict
                                       else {'sample_age_max_s': 0.0})

    arm = {}
    for predict in (True, False):
        m = run(predict)
        assert m['funnel_breaches'] == 0, predict
        assert max(m['joints'][j]['max_abs_deg'] for j in ('boom', 'arm')) < 1.5  # diverged: 59
        arm[predict] = m['joints']['arm']['max_abs_deg']
    assert arm[True] < 0.95 * arm[False], arm


@functools.lru_cache(maxsize=None)
def run_commissioned(controller: str) -> dict:
    """20 s of ``sandbag``, seed 0, the controller commissioned.

    With the deadband the ramp test measures on the plant (what ``exca_eval compare
    --commissioned`` runs).
    """
    from exca_funnel_control.evaluation.deadband_id import measured_deadband
    deadband = measured_deadband(seed=0)
    assert deadband == pytest.approx(0.15, abs=0.01)     # the plant's 0.15 V
    record, _ = evaluate(controller, 'sandbag', seed=0, duration_s=20.0, deadband_V=deadband)
    return record


def test_commissioned_c1_stays_in_its_funnel_on_the_sandbag_run() -> None:
    """The paper's bench test (30 kg sandbags, sensor noise) with the deadband measured first.

    C1 inside its funnel, its boom and arm within 2 % of uncommissioned (whose adaptive deadband
    finds much of the plant's 0.15 V itself: 0.439 / 0.549 deg against 0.433 / 0.628), and its
    boom below C3's (docs/results.md; the paper's 0.17 / 0.33 deg bars are not met at the gains
    of the rule: README, "Known limits").
    """
    c1 = run_commissioned('C1')
    assert c1['funnel_breaches'] == 0
    plain, _ = evaluate('C1', 'sandbag', seed=0, duration_s=20.0)
    for joint in ('boom', 'arm'):
        assert c1['joints'][joint]['max_abs_deg'] <= 1.02 * plain['joints'][joint]['max_abs_deg']
    c3 = run_commissioned('C3')
    assert c1['joints']['boom']['max_abs_deg'] < c3['joints']['boom']['max_abs_deg']


def test_predicting_over_the_sample_age_keeps_the_arm_accurate_with_sensor_latency() -> None:
    """One sensor period (5 ms) of latency costs C1's arm when the samples are used as they are.

    0.40 deg, commissioned, nominal, 10 s; predicted over their age it is about a ninth less (0.35
    deg) and stays near its latency-free error.
    """
    from exca_funnel_control.control.factory import make_controller
    from exca_funnel_control.evaluation.closed_loop import (
        make_scenario,
        PLANT_DEVIATION,
        run_closed_loop,
    )
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.sensors import Sensors, SensorSettings

    def arm_max(latency_s: float, max_age_s: float) -> float:
        ref = LevelingPass()
        plant = ExcavatorPlant(deviation=PLANT_DEVIATION, scenario=make_scenario('nominal'))
        sensors = Sensors(plant.kin, SensorSettings(latency_s=latency_s),
                          np.random.default_rng(0))
        c = make_controller('C1', deadband_V=0.15,
                            gains_overrides={'sample_age_max_s': max_age_s})
        trace = run_closed_loop(c, plant, sensors, ref.sample, 10.0,
                                plant.equilibrium(ref.q_start))
        assert trace.breaches == 0
        return float(np.degrees(np.abs(trace.array('q') - trace.array('q_ref'))[:, 1].max()))

    as_they_are = arm_max(0.005, 0.0)
    predicted = arm_max(0.005, 0.02)
    assert predicted < 0.95 * as_they_are, (predicted, as_they_are)
    assert predicted < 1.3 * arm_max(0.0, 0.02)


# ------------------------------------------------------------------ bridge and plants
def test_the_bridge_applies_each_command_one_tick_late() -> None:
    """Through a 100 Hz bridge the plant gets the command of the previous control step."""
    from exca_funnel_control.evaluation.closed_loop import run_closed_loop
    from exca_funnel_control.model.types import ControlOutput
    from exca_plant_sim.bridge import BridgeSettings
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.sensors import Sensors, SensorSettings

    class Ramp:
        """Commands k * 0.1 V on step k, whatever it measures."""

        def __init__(self) -> None:
            self.k = 0

        def restart_funnel(self, t: float) -> None:
            pass

        def step(self, t, dt, meas, ref):  # noqa: ANN001, ANN201
            self.k += 1
            return ControlOutput(u=np.full(3, 0.1 * self.k))

    got: list[float] = []

    class Spy(ExcavatorPlant):
        def step(self, t, x, u, dt):  # noqa: ANN001, ANN201
            got.append(float(u[0]))
            return super().step(t, x, u, dt)

    from exca_funnel_control.reference.leveling import LevelingPass
    ref = LevelingPass()
    for bridge, rate, want in ((None, 200.0, [0.1, 0.1, 0.2, 0.2, 0.3, 0.3]),
                               (BridgeSettings(100.0, 0.001), 100.0, [0.0, 0.1, 0.2])):
        got.clear()
        plant = Spy()
        sensors = Sensors(plant.kin, SensorSettings(rate_hz=rate, noise=False))
        run_closed_loop(Ramp(), plant, sensors, ref.sample, 0.03, plant.equilibrium(ref.q_start),
                        record=(), bridge=bridge)
        np.testing.assert_allclose(got, want, atol=1e-12)
    with pytest.raises(ValueError, match='bridge'):
        plant = Spy()
        run_closed_loop(Ramp(), plant, Sensors(plant.kin, SensorSettings(rate_hz=200.0)),
                        ref.sample, 0.03, plant.equilibrium(ref.q_start), record=(),
                        bridge=BridgeSettings(100.0))


def test_evaluate_on_a_corner_plant_records_it_and_holds_its_payload() -> None:
    record, trace = evaluate('PID', 'nominal', seed=1, duration_s=0.5, plant='heavy')
    assert record['plant']['name'] == 'heavy' and record['plant']['payload_kg'] == 100.0
    # the start state holds the 100 kg: no sag of the boom in the first 0.1 s
    q = trace.array('q')
    assert np.max(np.abs(q[:10, 0] - q[0, 0])) < 1e-3
    with pytest.raises(ValueError, match='not both'):
        from exca_funnel_control.model.params import PlantDeviation
        evaluate('PID', 'nominal', duration_s=0.1, plant='heavy', deviation=PlantDeviation())
    # the evaluation plant without --plant is what it was: no plant key
    plain, _ = evaluate('PID', 'nominal', seed=1, duration_s=0.1)
    assert 'plant' not in plain
