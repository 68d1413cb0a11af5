# SPDX-License-Identifier: Apache-2.0
"""``exca_eval commission --ros`` against ``plant_sim`` in its own process, over DDS.

The plant runs in real time with its shipped parameters (the nominal machine: valve gain
6.7e-8, rod edge ratio 0.5, deadband 0.1 V, spool 10 ms, oil 700 MPa); the test runs in
this process on the boom, with plant_sim's one-period command delay (5 ms) given as the
bridge's. About 30 s.
"""
from __future__ import annotations

from pathlib import Path
import sys

import pytest

pytest.importorskip('rclpy')

from exca_funnel_control.evaluation import commission as cm  # noqa: E402
from exca_funnel_control.evaluation.deadband_id import RampSettings  # noqa: E402
from exca_funnel_control.evaluation.identify import run_on_bus  # noqa: E402
from exca_funnel_control.model.params import load_machine  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_deadband_ros import plant  # noqa: E402,F401  (the plant_sim fixture)

# real-time ROS processes: run apart from the other tests, one at a time (pytest.ini, "serial")
pytestmark = pytest.mark.serial


def test_commissioning_over_dds_measures_plant_sim(plant: int) -> None:  # noqa: F811
    machine = load_machine()
    settings = cm.CommissionSettings(
        joints=(0,), io_delay_s=0.005,
        ramp=RampSettings(joints=(0,), settle_s=0.3, hold_s=1.0, rest_s=0.3))
    logs: list[str] = []
    # stale 1.5 s: the shared VM stalls a process for up to about 1 s now and then
    test = run_on_bus(None, stale_timeout_s=1.5, start_timeout_s=30.0, log=logs.append,
                      domain_id=plant, test=cm.Commissioning(machine, settings),
                      pressures=True, name='exca_commission', label='commission')
    assert test.aborted is None, logs
    assert 'commission: deadband boom +' in logs and 'commission: done' in logs
    summ = cm.summary(test.estimates(), machine)
    h = machine.hydraulics
    boom = summ['per_joint']['boom']
    for d in ('extend', 'retract'):
        assert boom[d]['valve_gain'] == pytest.approx(h.valve_gain, rel=0.08), d
        assert boom[d]['rod_edge_ratio'] == pytest.approx(h.rod_edge_ratio, rel=0.12), d
        assert boom[d]['deadband_V'] == pytest.approx(h.deadband_V, abs=0.03), d
    assert boom['spool_tau_s'] == pytest.approx(h.spool_tau_s, abs=0.006)
    assert boom['beta_e_Pa'] == pytest.approx(h.beta_e_Pa, rel=0.15)
