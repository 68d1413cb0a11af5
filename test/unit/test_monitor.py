# SPDX-License-Identifier: Apache-2.0
"""The controller's plausibility rules and valve watchdog (exca_funnel_control.safety.monitor).

Pure unit tests, hand values, no ROS.
"""
from __future__ import annotations

import math
from pathlib import Path
import re

import numpy as np
import pytest

from exca_funnel_control.safety.monitor import (
    DIRECTION,
    ImplausibleInput,
    InputStream,
    JointStateCheck,
    MonitorSettings,
    PressureCheck,
    ValveWatchdog,
)

Q0 = np.array([0.1656, -0.8577, -1.4024])       # rad
Q_LO, Q_HI = np.array([-0.4, -2.8, -3.2]), np.array([1.2, -0.4, 0.6])
P0 = np.array([5.8e6, 2.0e6, 2.0e6, 9.8e6, 0.9e6, 2.0e6])   # Pa
S = MonitorSettings()
T = 0.05                                         # s, stale_timeout


# ------------------------------------------------------------------ settings
@pytest.mark.parametrize('kwargs, text', [
    ({'max_joint_speed_rad_s': (5.0, 0.0, 25.0)}, 'MonitorSettings.max_joint_speed_rad_s'),
    ({'max_joint_speed_rad_s': (5.0, 10.0)}, 'must be 3 speeds'),
    ({'jump_margin_rad': -0.1}, 'MonitorSettings.jump_margin_rad'),
    ({'pressure_min_Pa': 3e7}, 'must be < pressure_max_Pa'),
    ({'valve_watchdog_window_s': 0.0}, 'MonitorSettings.valve_watchdog_window_s'),
    ({'pressure_freeze_timeout_s': math.nan}, 'pressure_freeze_timeout_s'),
])
def test_bad_settings_are_refused_naming_the_field(kwargs: dict, text: str) -> None:
    with pytest.raises(ValueError, match=text):
        MonitorSettings(**kwargs)


# ------------------------------------------------------------------ stale, frozen, late
def test_stream_problems_in_order_stale_frozen_late_ahead() -> None:
    s = InputStream('/joint_states', changes='header.stamp has not changed')
    assert s.problem(1.0, T) == 'no /joint_states received yet'
    s.accept(1.00, True, 1.00)
    assert s.problem(1.04, T, T, check_age=True) is None
    assert s.problem(1.06, T, T, check_age=True).startswith(
        '/joint_states is stale: last received 0.060 s ago')
    # messages keep coming, the stamp does not change: frozen, named as such
    for t in (1.02, 1.04, 1.06):
        s.accept(t, False, None)
    assert s.problem(1.06, T, T, check_age=True) == (
        '/joint_states is frozen: messages come but header.stamp has not changed for '
        '0.060 s, sample 0.060 s old (limit 0.050 s)')
    assert s.problem(1.06, T, T, detail=False) == '/joint_states is frozen'
    assert s.problem(1.06, T, 0.0) is None          # freeze and age checks off
    # over a real link (20 ms transport) a repeated stamp is "late" before it is "frozen"
    # by receive time: it is named a freeze all the same
    r = InputStream('/joint_states', changes='header.stamp has not changed')
    r.accept(1.02, True, 1.00)
    r.accept(1.04, False)
    assert r.problem(1.055, T, T, check_age=True) == (
        '/joint_states is frozen: messages come but header.stamp has not changed for '
        '0.035 s, sample 0.055 s old (limit 0.050 s)')
    # a new stamp, but taken 80 ms ago: late (needs check_age)
    s.accept(1.07, True, 0.99)
    assert s.problem(1.07, T, T, check_age=True) == (
        '/joint_states is late: its newest sample (header.stamp) is 0.080 s old '
        '(stale_timeout 0.050 s)')
    assert s.problem(1.07, T, T, check_age=False) is None
    # stamped 60 ms in the future: the sender's clock is ahead (needs check_age); 50 ms
    # ahead is still within the rule, as 50 ms old is
    s.accept(1.08, True, 1.14)
    assert s.problem(1.08, T, T, check_age=True) == (
        "/joint_states is ahead of this node's clock: its newest sample (header.stamp) is "
        "0.060 s in the future (stale_timeout 0.050 s); are the two clocks synchronised?")
    assert s.problem(1.08, T, T, check_age=True, detail=False) == (
        "/joint_states is ahead of this node's clock")
    assert s.problem(1.08, T, T, check_age=False) is None
    s.accept(1.09, True, 1.14 - 1e-3)
    assert s.problem(1.09, T, T, check_age=True) is None
    s.error = 'position of arm_joint is nan'
    assert s.problem(1.07, T) == 'last /joint_states was invalid (position of arm_joint is nan)'
    s.clear()
    s.error = None
    assert s.problem(1.07, T) == 'no /joint_states received yet'


def test_stream_delay_is_the_smallest_receive_minus_stamp_since_it_was_taken() -> None:
    s = InputStream('/joint_states')
    assert s.take_delay_min() is None
    for rx, stamp in ((1.003, 1.000), (1.006, 1.005), (1.014, 1.010)):
        s.accept(rx, True, stamp)
    s.accept(1.02, False, None)                     # a repeat does not count
    assert s.take_delay_min() == pytest.approx(0.001)
    assert s.take_delay_min() is None               # forgotten once taken
    s.accept(1.03, True, 1.05)                      # stamps from the future: negative
    assert s.take_delay_min() == pytest.approx(-0.02)
    s.accept(0.0, True, 100.0, clock_started=False)  # simulated time before its /clock
    assert s.take_delay_min() is None and s.stamp_s == 100.0


# ------------------------------------------------------------------ joint plausibility
def test_joint_check_repeat_is_not_fresh_and_a_jump_is_implausible() -> None:
    c = JointStateCheck(S, Q_LO, Q_HI)
    assert c.check(10.000, Q0) is True
    assert c.check(10.000, Q0) is False              # same stamp: the same sample again
    # 5 ms later the arm may move 10 rad/s x 5 ms + 0.02 rad = 0.07 rad
    assert c.check(10.005, Q0 + [0.0, 0.069, 0.0]) is True
    with pytest.raises(ImplausibleInput, match=(
            r'implausible jump: arm_joint moved \+0.0720 rad in 0.0050 s, more than '
            r'max_joint_speed 10 rad/s x dt \+ jump_margin 0.02 rad = 0.0700 rad from the '
            r'last accepted sample')):
        c.check(10.010, Q0 + [0.0, 0.141, 0.0])
    # the rejected sample is not the reference: the next one is judged against 10.005
    with pytest.raises(ImplausibleInput, match=r'moved \+0.1520 rad in 0.0100 s'):
        c.check(10.015, Q0 + [0.0, 0.221, 0.0])
    assert c.check(10.020, Q0 + [0.0, 0.069, 0.0]) is True
    # a long gap allows a long way; a stamp from the past is compared by |dt|
    assert c.check(11.020, Q0) is True
    assert c.check(11.015, Q0 + 0.01) is True


def test_joint_check_a_rejected_sample_never_becomes_the_reference() -> None:
    """Finding 1 of issue 17 (the rule).

    A sample stamped far ahead, then a real-time sample 0.08 rad off. Before, the bogus sample was
    the jump's reference and |dt| huge, so the jump passed. Judged on arrival, the bogus stamp is
    rejected, and the jump is judged against the last accepted sample.
    """
    c = JointStateCheck(S, Q_LO, Q_HI)
    assert c.check(10.000, Q0, rx_s=10.002, age_limit_s=T) is True
    with pytest.raises(ImplausibleInput, match=(
            r"implausible stamp: header.stamp 1000010.000000 s is 999999.993 s ahead of "
            r"this node's clock on arrival \(limit \+-0.050 s")):
        c.check(1e6 + 10.0, Q0, rx_s=10.007, age_limit_s=T)
    with pytest.raises(ImplausibleInput, match=r'boom_joint moved \+0.0800 rad in 0.0100 s'):
        c.check(10.010, Q0 + [0.08, 0.0, 0.0], rx_s=10.012, age_limit_s=T)
    # without the age rule (check_sample_age false) the bogus stamp is taken, but the
    # receive times bound the allowance: 10 ms apart + 50 ms of jitter, not 1e6 s
    c = JointStateCheck(S, Q_LO, Q_HI)
    c.check(10.000, Q0, rx_s=10.002, age_limit_s=None)
    assert c.check(1e6 + 10.0, Q0, rx_s=10.007) is True
    with pytest.raises(ImplausibleInput, match=r'boom_joint moved \+0.5000 rad in 0.0550 s'):
        c.check(10.010, Q0 + [0.5, 0.0, 0.0], rx_s=10.012, age_limit_s=T)


@pytest.mark.parametrize('stamp, rx, text', [
    (0.0, 10.0, 'header.stamp 0.000000 s is zero (the sender does not stamp its samples)'),
    (9.9, 10.0, 'header.stamp 9.900000 s is 0.100 s old on arrival'),
    (10.06, 10.0, "is 0.060 s ahead of this node's clock on arrival"),
])
def test_joint_check_judges_every_stamp_on_arrival(stamp: float, rx: float, text: str
                                                   ) -> None:
    c = JointStateCheck(S, Q_LO, Q_HI)
    c.check(rx - 0.005, Q0, rx_s=rx - 0.004, age_limit_s=T)
    with pytest.raises(ImplausibleInput, match=re.escape(text)):
        c.check(stamp, Q0, rx_s=rx, age_limit_s=T)
    assert c.check(rx - 0.04, Q0, rx_s=rx, age_limit_s=T) is True    # 40 ms old: fine
    assert c.check(stamp, Q0) is True               # no age limit given: not judged


@pytest.mark.parametrize('qd, shown', [
    ([0.0, 50.0, 0.0], 'arm_joint = 50 rad/s, faster than max_joint_speed 10 rad/s'),
    ([1e308, 0.0, 0.0], 'boom_joint = 1e+308 rad/s, faster than max_joint_speed 5 rad/s'),
    ([0.0, 0.0, -25.1], 'bucket_joint = -25.1 rad/s'),
])
def test_joint_check_rejects_impossible_velocities(qd: list[float], shown: str) -> None:
    """Issue 17, 7b: a finite but impossible JointState.velocity is rejected."""
    c = JointStateCheck(S, Q_LO, Q_HI)
    with pytest.raises(ImplausibleInput, match='implausible velocity: ' + re.escape(shown)):
        c.check(1.0, Q0, np.array(qd))
    assert c.check(1.0, Q0, np.array([4.9, -9.9, 24.9])) is True


def test_joint_check_a_new_pose_is_confirmed_by_samples_that_agree() -> None:
    """A plant restart: the first samples at the new pose are rejected.

    Once pose_confirm_samples (3) consecutive ones agree, the pose is the reference again.
    """
    c = JointStateCheck(S, Q_LO, Q_HI)
    c.check(1.000, Q0)
    new = Q0 + [0.0, 0.5, 0.0]
    for k in (1, 2):
        with pytest.raises(ImplausibleInput, match='implausible jump'):
            c.check(1.000 + 0.005 * k, new)
    assert c.check(1.015, new) is True                 # the third agrees: confirmed
    assert c.check(1.020, new + 0.001) is True
    # samples that do not agree with each other (noise) never confirm anything
    c = JointStateCheck(S, Q_LO, Q_HI)
    c.check(1.000, Q0)
    for k in range(1, 10):                             # (from 60 ms on 0.3 rad is possible)
        with pytest.raises(ImplausibleInput, match='implausible jump'):
            c.check(1.000 + 0.005 * k, Q0 + [0.3 * (-1) ** k, 0.0, 0.0])
    assert c.check(1.050, Q0) is True                  # the last accepted is still Q0


def test_reset_needs_a_run_of_valid_samples_after_a_rejected_one() -> None:
    """Issue 17, 7c: alternating bad and good samples never let ~/reset through."""
    s = InputStream('/joint_states')
    assert s.reset_problem(3) is None                    # nothing rejected: no wait
    for k in range(10):                                  # bad, good, bad, good, ...
        s.reject('position of arm_joint is nan')
        assert s.reset_problem(3) is not None
        s.accept(1.0 + 0.01 * k, True, 1.0 + 0.01 * k)
        assert s.reset_problem(3) == ('/joint_states: 1 valid sample(s) since the last '
                                      'invalid one, a reset needs 3 in a row '
                                      '(monitor.reset_valid_samples)')
    s.accept(1.2, False, 1.09)                           # a repeated stamp: not new
    assert s.valid_run == 1
    s.accept(1.21, True, 1.21)
    assert s.reset_problem(3) is not None
    s.accept(1.22, True, 1.22)
    assert s.reset_problem(3) is None
    s.clear_rejection()
    assert s.valid_run is None and s.reset_problem(3) is None
    # an unstamped stream (the pressures): every valid message counts, changed or not
    p = InputStream('/cylinder_pressures')
    p.reject('pressure: expected 6 values')
    for k in range(3):
        p.accept(2.0 + 0.01 * k, False)
    assert p.reset_problem(3) is None


@pytest.mark.parametrize('j, value, shown', [
    (0, 1.26, 'boom_joint = 1.26 rad, outside its limits [-0.4000, 1.2000] rad'),
    (1, -0.34, 'arm_joint = -0.34 rad, outside its limits [-2.8000, -0.4000] rad'),
    (2, 1e6, 'bucket_joint = 1e+06 rad'),
])
def test_joint_check_rejects_positions_beyond_the_limits(j: int, value: float, shown: str
                                                          ) -> None:
    c = JointStateCheck(S, Q_LO, Q_HI)
    q = Q0.copy()
    q[j] = value
    with pytest.raises(ImplausibleInput, match='implausible position: ' + shown.replace(
            '[', r'\[').replace(']', r'\]').replace('+', r'\+')):
        c.check(1.0, q)
    inside = Q0.copy()
    inside[j] = (Q_HI[j] + 0.049) if value > Q_HI[j] else (Q_LO[j] - 0.049)
    assert JointStateCheck(S, Q_LO, Q_HI).check(1.0, inside) is True     # within the margin


# ------------------------------------------------------------------ pressures
def test_pressure_check_range_and_change() -> None:
    c = PressureCheck(S)
    assert c.check(P0) is True
    assert c.check(P0.copy()) is False               # bit-identical: unchanged
    assert c.check(P0 + 1.0) is True
    low = P0.copy()
    low[1] = -0.75e6
    with pytest.raises(ImplausibleInput, match=r'boom_rod = -0.75 MPa, outside \[-0.7, 25\] MPa'):
        c.check(low)
    high = P0.copy()
    high[4] = 26e6
    with pytest.raises(ImplausibleInput, match='bucket_cap = 26 MPa'):
        c.check(high)
    # a cavitating chamber reads at or a little below 0 (gauge): plausible
    cavitating = P0.copy()
    cavitating[2] = -0.15e6
    assert c.check(cavitating) is True


#: 4-20 mA transducer of a 0-25 MPa span: 0 mA (a broken wire, no supply) reads -25 %
DEAD_4_20_MA_PA = (0.0 - 4.0) / 16.0 * 25e6


def test_a_cavitating_chamber_never_trips_the_pressure_rules() -> None:
    """Issue 13, item 4: a chamber at tank pressure or at vacuum fires no rule.

    Tank pressure 0.3 MPa, vacuum -0.1 MPa (gauge), read with the paper's 0.07 MPa transducer noise
    (as 1 sigma, pessimistic: the paper gives +-0.07 MPa), 200 samples/s for 60 s, on all six
    channels: no rule fires, the stuck rule on (0.2 s, the paper's bench).
    """
    rng = np.random.default_rng(13)
    settings = MonitorSettings(pressure_stuck_timeout_s=0.2)
    for true_Pa in (0.3e6, -0.1e6):
        c = PressureCheck(settings)
        samples = true_Pa + rng.normal(0.0, 0.07e6, size=(60 * 200, 6))
        for k, p in enumerate(samples):
            c.check(p, t=k * 0.005)
        assert samples.min() < 0.05e6            # the old 0.05 MPa minimum would trip
    assert samples.min() > S.pressure_min_Pa + 0.2e6     # margin left for the offset


def test_a_dead_or_stuck_transducer_trips_the_pressure_rules() -> None:
    c = PressureCheck(S)
    dead = P0.copy()
    dead[3] = DEAD_4_20_MA_PA                        # -6.25 MPa
    with pytest.raises(ImplausibleInput, match=r'arm_rod = -6.25 MPa, outside \[-0.7, 25\]'):
        c.check(dead)
    # stuck: one channel repeats its value bit for bit (a frozen ADC, a bridge holding a
    # dead channel at its last value or at 0 Pa) while the others are noisy
    rng = np.random.default_rng(1)
    for stuck_value in (0.0, 2.0e6):
        c = PressureCheck(MonitorSettings(pressure_stuck_timeout_s=0.2))
        fired = None
        for k in range(100):
            p = P0 + rng.normal(0.0, 0.07e6, 6)
            p[2] = stuck_value
            try:
                c.check(p, t=k * 0.005)
            except ImplausibleInput as exc:
                fired = (k * 0.005, str(exc))
                break
        assert fired is not None and fired[0] == pytest.approx(0.205)
        assert fired[1].startswith(f'pressure arm_cap stuck at {stuck_value / 1e6:.6g} MPa: '
                                   'bit-identical for 0.205 s (pressure_stuck_timeout 0.2 s')
    # off by default: a bench replaying constant pressures does not trip it
    c = PressureCheck(S)
    for k in range(1000):
        c.check(P0, t=k * 0.005)


def _faults_md_thresholds() -> dict[str, str]:
    """Return the `monitor.*` rows of docs/faults.md's parameter table: name -> default text."""
    text = (Path(__file__).resolve().parents[2] / 'docs' / 'faults.md').read_text()
    table = text[text.index('## Controller parameters'):]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) >= 2 and cells[0].startswith('`monitor.'):
            rows[cells[0].strip('`')] = cells[1]
    return rows


def _numbers(text: str) -> list[float]:
    scale = {'MPa': 1e6, 'kPa': 1e3, 'ms': 1e-3}
    out = []
    for value, unit in re.findall(r'(-?\d+(?:\.\d+)?(?:e-?\d+)?)\s*(MPa|kPa|ms)?', text):
        out.append(float(value) * scale.get(unit, 1.0))
    return out


def test_faults_md_states_the_monitor_defaults() -> None:
    """docs/faults.md and MonitorSettings agree.

    Every field has a row, and the row's default is the field's (units MPa, kPa and ms converted).
    """
    import dataclasses
    rows = _faults_md_thresholds()
    for f in dataclasses.fields(MonitorSettings):
        name = f'monitor.{f.name}'
        assert name in rows, f'docs/faults.md has no row for {name}'
        default = getattr(S, f.name)
        if isinstance(default, bool):
            assert rows[name].lower().startswith(str(default).lower()), (name, rows[name])
            continue
        values = list(default) if isinstance(default, tuple) else [default]
        assert _numbers(rows[name])[:len(values)] == pytest.approx(values), (name, rows[name])


# ------------------------------------------------------------------ valve watchdog
def _feed(w: ValveWatchdog, u_arm: float, q_arm: list[float], t0: float = 0.0,
          dt: float = 0.01) -> list[tuple[float, str | None]]:
    out = []
    for k, qa in enumerate(q_arm):
        t = round(t0 + k * dt, 9)
        out.append((t, w.update(t, np.array([Q0[0], qa, Q0[2]]), np.array([0.0, u_arm, 0.0]))))
    return out


def test_watchdog_fires_when_a_large_command_does_not_move_the_joint() -> None:
    w = ValveWatchdog(S)
    verdicts = _feed(w, 4.0, [Q0[1]] * 40)                 # 4 V on the arm, nothing moves
    fired = [(t, r) for t, r in verdicts if r]
    assert fired[0][0] == pytest.approx(0.25)               # after the 0.25 s window
    assert fired[0][1].startswith('arm valve not responding (stuck valve?): +4.00 V (extend) '
                                  'for 0.250 s, but arm_joint moved only 0.0000 rad')


def test_watchdog_spares_a_moving_joint_braking_small_commands_and_off() -> None:
    # +4 V extends the arm cylinder: the arm crowds in, q2 falls (DIRECTION[1] = -1)
    assert DIRECTION == (1.0, -1.0, -1.0)
    moving = [Q0[1] - 0.002 * k for k in range(60)]
    assert not any(r for _, r in _feed(ValveWatchdog(S), 4.0, moving))
    # the wrong way (a valve stuck open the other way): fires
    wrong = [Q0[1] + 0.002 * k for k in range(60)]
    assert any(r for _, r in _feed(ValveWatchdog(S), 4.0, wrong))
    # braking: it first coasts the wrong way for 0.15 s, then follows
    braking = [Q0[1] + 0.003 * k if k < 15 else Q0[1] + 0.045 - 0.002 * (k - 15)
               for k in range(60)]
    assert not any(r for _, r in _feed(ValveWatchdog(S), 4.0, braking))
    assert not any(r for _, r in _feed(ValveWatchdog(S), 2.9, [Q0[1]] * 60))   # below 3 V
    off = ValveWatchdog(MonitorSettings(valve_watchdog_V=0.0))
    assert not any(r for _, r in _feed(off, 10.0, [Q0[1]] * 60))
    # a sign change restarts the window; reset() forgets it
    w = ValveWatchdog(S)
    _feed(w, 4.0, [Q0[1]] * 20)
    assert not any(r for _, r in _feed(w, -4.0, [Q0[1]] * 20, t0=0.2))
    w.reset()
    assert not any(r for _, r in _feed(w, -4.0, [Q0[1]] * 20, t0=0.4))


def test_monitor_and_faults_import_without_rclpy() -> None:
    """Pure core: the rules and the fault injection need numpy (and the core model) only."""
    import subprocess
    import sys
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import numpy as np\n"
            "from exca_funnel_control.safety.monitor import JointStateCheck, MonitorSettings\n"
            "from exca_plant_sim.faults import FaultInjector, FaultSchedule\n"
            "JointStateCheck(MonitorSettings(), [-1.0] * 3, [1.0] * 3).check(0.0, np.zeros(3))\n"
            "FaultInjector(FaultSchedule(), np.random.default_rng(0))\n")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
