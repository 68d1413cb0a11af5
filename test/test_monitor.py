"""The controller's plausibility rules and valve watchdog (exca_funnel_control.monitor):
pure unit tests, hand values, no ROS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from exca_funnel_control.monitor import (
    DIRECTION, ImplausibleInput, InputStream, JointStateCheck, MonitorSettings, PressureCheck,
    ValveWatchdog)

Q0 = np.array([0.1656, -0.8577, -1.4024])       # rad
Q_LO, Q_HI = np.array([-0.4, -2.8, -3.2]), np.array([1.2, -0.4, 0.6])
P0 = np.array([5.8e6, 2.0e6, 2.0e6, 9.8e6, 0.9e6, 2.0e6])   # Pa
S = MonitorSettings()
T = 0.05                                         # s, stale_timeout


# ------------------------------------------------------------------ settings
@pytest.mark.parametrize("kwargs, text", [
    ({"max_joint_speed_rad_s": (5.0, 0.0, 25.0)}, "MonitorSettings.max_joint_speed_rad_s"),
    ({"max_joint_speed_rad_s": (5.0, 10.0)}, "must be 3 speeds"),
    ({"jump_margin_rad": -0.1}, "MonitorSettings.jump_margin_rad"),
    ({"pressure_min_Pa": 3e7}, "must be < pressure_max_Pa"),
    ({"valve_watchdog_window_s": 0.0}, "MonitorSettings.valve_watchdog_window_s"),
    ({"pressure_freeze_timeout_s": math.nan}, "pressure_freeze_timeout_s"),
])
def test_bad_settings_are_refused_naming_the_field(kwargs: dict, text: str) -> None:
    with pytest.raises(ValueError, match=text):
        MonitorSettings(**kwargs)


# ------------------------------------------------------------------ stale, frozen, late
def test_stream_problems_in_order_stale_frozen_late_ahead() -> None:
    s = InputStream("/joint_states", changes="header.stamp has not changed")
    assert s.problem(1.0, T) == "no /joint_states received yet"
    s.accept(1.00, True, 1.00)
    assert s.problem(1.04, T, T, check_age=True) is None
    assert s.problem(1.06, T, T, check_age=True).startswith(
        "/joint_states is stale: last received 0.060 s ago")
    # messages keep coming, the stamp does not change: frozen, named as such
    for t in (1.02, 1.04, 1.06):
        s.accept(t, False, None)
    assert s.problem(1.06, T, T, check_age=True) == (
        "/joint_states is frozen: messages come but header.stamp has not changed for "
        "0.060 s, sample 0.060 s old (limit 0.050 s)")
    assert s.problem(1.06, T, T, detail=False) == "/joint_states is frozen"
    assert s.problem(1.06, T, 0.0) is None          # freeze and age checks off
    # over a real link (20 ms transport) a repeated stamp is "late" before it is "frozen"
    # by receive time: it is named a freeze all the same
    r = InputStream("/joint_states", changes="header.stamp has not changed")
    r.accept(1.02, True, 1.00)
    r.accept(1.04, False)
    assert r.problem(1.055, T, T, check_age=True) == (
        "/joint_states is frozen: messages come but header.stamp has not changed for "
        "0.035 s, sample 0.055 s old (limit 0.050 s)")
    # a new stamp, but taken 80 ms ago: late (needs check_age)
    s.accept(1.07, True, 0.99)
    assert s.problem(1.07, T, T, check_age=True) == (
        "/joint_states is late: its newest sample (header.stamp) is 0.080 s old "
        "(stale_timeout 0.050 s)")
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
    s.error = "position of arm_joint is nan"
    assert s.problem(1.07, T) == "last /joint_states was invalid (position of arm_joint is nan)"
    s.clear()
    s.error = None
    assert s.problem(1.07, T) == "no /joint_states received yet"


def test_stream_delay_is_the_smallest_receive_minus_stamp_since_it_was_taken() -> None:
    s = InputStream("/joint_states")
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
            r"implausible jump: arm_joint moved \+0.0720 rad in 0.0050 s, more than "
            r"max_joint_speed 10 rad/s x dt \+ jump_margin 0.02 rad = 0.0700 rad")):
        c.check(10.010, Q0 + [0.0, 0.141, 0.0])
    # the jumped-to sample is the reference now: a restart costs one sample, not forever
    assert c.check(10.015, Q0 + [0.0, 0.141, 0.0]) is True
    # a long gap allows a long way; a stamp from the past is compared by |dt|
    assert c.check(11.015, Q0) is True
    assert c.check(11.010, Q0 + 0.01) is True


@pytest.mark.parametrize("j, value, shown", [
    (0, 1.26, "boom_joint = 1.26 rad, outside its limits [-0.4000, 1.2000] rad"),
    (1, -0.34, "arm_joint = -0.34 rad, outside its limits [-2.8000, -0.4000] rad"),
    (2, 1e6, "bucket_joint = 1e+06 rad"),
])
def test_joint_check_rejects_positions_beyond_the_limits(j: int, value: float, shown: str
                                                          ) -> None:
    c = JointStateCheck(S, Q_LO, Q_HI)
    q = Q0.copy()
    q[j] = value
    with pytest.raises(ImplausibleInput, match="implausible position: " + shown.replace(
            "[", r"\[").replace("]", r"\]").replace("+", r"\+")):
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
    low[1] = -0.6e6
    with pytest.raises(ImplausibleInput, match=r"boom_rod = -0.6 MPa, outside \[0.05, 25\] MPa"):
        c.check(low)
    dead = np.zeros(6)                               # a dead transducer bus reads 0 Pa
    with pytest.raises(ImplausibleInput, match="boom_cap = 0 MPa"):
        c.check(dead)
    high = P0.copy()
    high[4] = 26e6
    with pytest.raises(ImplausibleInput, match="bucket_cap = 26 MPa"):
        c.check(high)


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
    assert fired[0][1].startswith("arm valve not responding (stuck valve?): +4.00 V (extend) "
                                  "for 0.250 s, but arm_joint moved only 0.0000 rad")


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
            "from exca_funnel_control.monitor import JointStateCheck, MonitorSettings\n"
            "from exca_plant_sim.faults import FaultInjector, FaultSchedule\n"
            "JointStateCheck(MonitorSettings(), [-1.0] * 3, [1.0] * 3).check(0.0, np.zeros(3))\n"
            "FaultInjector(FaultSchedule(), np.random.default_rng(0))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
