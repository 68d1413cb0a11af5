# SPDX-License-Identifier: Apache-2.0
"""Fuzzing every subscription of ``funnel_controller`` and ``plant_sim`` (hypothesis).

What is fed: random and adversarial messages on /joint_states, /cylinder_pressures,
/funnel_controller/joint_trajectory, /emergency_stop (controller) and /valve_voltages
(plant): wrong lengths; names missing, repeated, unknown or empty; NaN, +-inf, huge and
denormal values; out-of-order, repeated and out-of-range stamps and durations; bursts at
1 kHz of simulated time between control ticks; a clock that jumps back.

What must hold (docs/ros_interface.md, "Fail-safe"):

* no callback raises, and malformed data (the message rules of docs/ros_interface.md,
  re-implemented here as the oracle) is *rejected*: 0 V at once and a fault naming the
  topic, not an internal error of the node. Well-formed data may be rejected the same
  way by the node's plausibility rules (exca_funnel_control/safety/monitor.py) or taken; the
  oracle is one-sided so that those rules can change without this file;
* every /valve_voltages command has 3 finite values within +-10 V;
* the node never moves on bad data: 0 V at once when an invalid input or an e-stop
  arrives, 0 V on every tick while the node reports ERROR, and no command but 0 V after
  such an event until a reset (no example sends a valid trajectory after one);
* the node keeps working: afterwards valid inputs and ``~/reset`` bring it back to
  RUNNING with a finite command;
* the plant applies 0 V after a malformed command, the clipped command after a valid one,
  and its own sensor messages stay finite whatever it is sent.

The bulk of the examples call the nodes' callbacks directly (the callables rclpy's
executor would call, found through ``node.subscriptions``, ``node.timers`` and
``node.services``) on nodes in a private rclpy context, with the publishers' ``publish``
replaced by recorders: no DDS round trip, so a few hundred examples run in seconds. The
controller runs on simulated time that the test sets through its /clock callback. The
flood of a controller process at 1 kHz per topic through DDS is
test/system/test_controller_process.py.

Reproducible: every property runs with ``derandomize=True`` and no example database, so
CI draws the same examples every run. ``EXCA_FUZZ_SCALE=4`` (an environment variable)
multiplies every example count for a longer local run. The counts of examples tried are
printed at the end of the module (and stored as the ``hypothesis_examples`` property of
each test in a JUnit XML report).
"""
from __future__ import annotations

import collections
from collections.abc import Callable, Iterator, Sequence
import functools
import math
import os
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
hypothesis = pytest.importorskip('hypothesis')

from builtin_interfaces.msg import Duration, Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from hypothesis import given, HealthCheck, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from exca_funnel_control.model.params import JOINT_NAMES, load_machine  # noqa: E402
from exca_funnel_control.ros import parameters as controller_parameters  # noqa: E402
from exca_funnel_control.ros.common import (  # noqa: E402
    float_array_msg,
    joint_state_msg,
    PRESSURE_LABELS,
    seconds_to_time,
    time_to_seconds,
)
from exca_funnel_control.ros.controller_node import FunnelControllerNode  # noqa: E402
from exca_funnel_control.ros.reporter import Level, status_source  # noqa: E402
from exca_funnel_control.testing import print_past_capture, private_context  # noqa: E402
from exca_plant_sim import plant_node  # noqa: E402
from exca_plant_sim.plant import ExcavatorPlant  # noqa: E402
from exca_plant_sim.plant_node import PlantSimNode  # noqa: E402

# Adversarial inputs overflow the core's float arithmetic on purpose (1e308 rad, Pa) before
# the node's checks turn the result into a fault; numpy's warnings about it are expected.
pytestmark = [pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning'),
              pytest.mark.filterwarnings('ignore:invalid value encountered:RuntimeWarning')]

MACHINE = load_machine()
U_MAX_V = float(MACHINE.hydraulics.u_max_V)              # 10 V
Q0 = np.array([0.1656, -0.8577, -1.4024])                # rad, start of the leveling pass
P0 = ExcavatorPlant().equilibrium(Q0)[6:12]              # Pa, the pressures that hold it
T_START = 100.0                                          # s, simulated time of the first tick
DT = 0.01                                                # s, one control period

SCALE = max(1, int(os.environ.get('EXCA_FUZZ_SCALE', '1')))
#: examples tried per property, filled in by the tests, printed at the end of the module
EXAMPLES: collections.Counter[str] = collections.Counter()


def fuzz_settings(max_examples: int) -> settings:
    """Reproducible (derandomized, no database), no deadline: a VM stall is not a bug."""
    return settings(max_examples=max_examples * SCALE, derandomize=True, database=None,
                    deadline=None, print_blob=False,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


@pytest.fixture(scope='module')
def context() -> Iterator[Any]:
    """Yield a private rclpy context for the whole module (nodes are made per example)."""
    with private_context() as ctx:
        yield ctx


@pytest.fixture(scope='module', autouse=True)
def machine_loaded_once() -> Iterator[None]:
    """Nodes are built per example.

    Parse config/excavator.yaml once, not every time (pure-Python YAML is most of a node's
    start-up; Machine is frozen, so sharing it changes nothing). Parameter handling has its own
    tests.
    """
    cached = functools.lru_cache(maxsize=None)(load_machine)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(controller_parameters, 'load_machine', cached)   # configure's loader
        mp.setattr(plant_node, 'load_machine', cached)
        yield


@pytest.fixture(scope='module', autouse=True)
def example_report(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    lines = [f'  {name}: {count} examples' for name, count in sorted(EXAMPLES.items())]
    text = '\ntest_fuzz_subscriptions: examples tried per property\n' + '\n'.join(lines)
    print_past_capture(request, text)


@pytest.fixture
def count(request: pytest.FixtureRequest, record_property: Callable[[str, Any], None]
          ) -> Iterator[Callable[[], None]]:
    name = request.node.name

    def tick() -> None:
        EXAMPLES[name] += 1
    yield tick
    record_property('hypothesis_examples', EXAMPLES[name])


# ------------------------------------------------------------------------- strategies
NAN, INF = math.nan, math.inf
#: values a broken bridge or a bit flip produces
NASTY = [NAN, -NAN, INF, -INF, 1.7976931348623157e308, -1.7976931348623157e308, 5e-324,
         -0.0, 1e6, -1e6, 1e-300, 2.0**63]
UNKNOWN_NAMES = ['', 'stick_joint', 'Boom_joint', 'boom_joint ', ' arm_joint', 'bucket',
                 'joint_états', 'boom_joint/arm_joint']
nasty = st.sampled_from(NASTY)
any_float = st.one_of(nasty, st.floats(allow_nan=True, allow_infinity=True))
stamps = st.builds(Time, sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
durations = st.builds(Duration, sec=st.integers(-2**31, 2**31 - 1),
                      nanosec=st.integers(0, 2**32 - 1))


def plausible(centre: float, width: float) -> st.SearchStrategy[float]:
    return st.floats(centre - width, centre + width, allow_nan=False, allow_infinity=False)


def value_for(name: str) -> st.SearchStrategy[float]:
    """Return a position for ``name``: mostly near Q0 for a known joint, else anything."""
    if name in JOINT_NAMES:
        near = plausible(float(Q0[JOINT_NAMES.index(name)]), 0.02)
        return st.one_of(near, near, near, any_float)        # 3 : 1
    return any_float


@st.composite
def name_lists(draw: st.DrawFn) -> list[str]:
    kind = draw(st.sampled_from(['valid', 'valid', 'extra', 'random']))
    if kind == 'valid':
        return list(draw(st.permutations(JOINT_NAMES)))
    if kind == 'extra':
        names = list(draw(st.permutations(JOINT_NAMES)))
        for extra in draw(st.lists(st.sampled_from(UNKNOWN_NAMES + list(JOINT_NAMES)),
                                   min_size=1, max_size=3)):
            names.insert(draw(st.integers(0, len(names))), extra)
        return names
    return draw(st.lists(st.sampled_from(UNKNOWN_NAMES + list(JOINT_NAMES)), max_size=7))


@st.composite
def joint_states(draw: st.DrawFn) -> JointState:
    names = draw(name_lists())
    n_pos = draw(st.one_of(st.just(len(names)), st.integers(0, 8)))
    pos = [draw(value_for(names[i] if i < len(names) else '')) for i in range(n_pos)]
    velocity = draw(st.one_of(
        st.just([]),
        st.lists(st.one_of(plausible(0.0, 0.01), any_float), min_size=len(names),
                 max_size=len(names)),
        st.lists(any_float, max_size=8)))
    msg = JointState(name=names, position=pos, velocity=velocity,
                     effort=draw(st.lists(any_float, max_size=4)))
    msg.header.stamp = draw(st.one_of(st.just(seconds_to_time(T_START)), stamps))
    msg.header.frame_id = draw(st.sampled_from(['', 'base_link', 'ü' * 3]))
    return msg


def joint_state_is_valid(msg: JointState) -> bool:
    """Check ``msg`` against the contract's rule, written independently of ros.common.

    Every required name exactly once, no repeated name, one position per name, velocity empty or
    one per name, the three joints' values finite.
    """
    names = list(msg.name)
    if len(set(names)) != len(names) or any(n not in names for n in JOINT_NAMES):
        return False
    if len(msg.position) != len(names) or len(msg.velocity) not in (0, len(names)):
        return False
    idx = [names.index(n) for n in JOINT_NAMES]
    values = [msg.position[i] for i in idx] + [msg.velocity[i] for i in idx if msg.velocity]
    return all(math.isfinite(v) for v in values)


@st.composite
def pressure_messages(draw: st.DrawFn) -> Float64MultiArray:
    size = draw(st.sampled_from([6, 6, 6, 0, 1, 3, 5, 7, 12]))
    data = [draw(st.one_of(*[plausible(float(P0[i % 6]), 2e5)] * 3, any_float))
            for i in range(size)]
    msg = Float64MultiArray(data=data)
    if draw(st.booleans()):       # the layout is not read: any layout must do
        msg.layout.dim = [MultiArrayDimension(label=draw(st.sampled_from(['', 'p', 'x' * 50])),
                                              size=draw(st.integers(0, 2**32 - 1)),
                                              stride=draw(st.integers(0, 2**32 - 1)))]
        msg.layout.data_offset = draw(st.integers(0, 2**32 - 1))
    return msg


def pressures_are_valid(msg: Float64MultiArray) -> bool:
    return len(msg.data) == 6 and all(math.isfinite(v) for v in msg.data)


@st.composite
def trajectories(draw: st.DrawFn) -> JointTrajectory:
    names = draw(name_lists())
    n_points = draw(st.integers(0, 5))
    times: list[Duration] = []
    if draw(st.booleans()):        # increasing times, spacings from 1 ns to days
        t = 0.0
        for _ in range(n_points):
            t += draw(st.sampled_from([0.0, 1e-9, 1e-3, 0.05, 0.5, 2.0, 1e5]))
            times.append(seconds_to_time(t))   # a Time has the same fields as a Duration
    else:
        times = [draw(durations) for _ in range(n_points)]
    msg = JointTrajectory(joint_names=names)
    msg.header.stamp = draw(st.one_of(st.just(Time()), stamps,
                                      st.just(seconds_to_time(T_START + 0.5))))
    for k in range(n_points):
        n = len(names)
        size = draw(st.one_of(st.just(n), st.integers(0, 5)))
        point = JointTrajectoryPoint(
            positions=[draw(value_for(names[i] if i < n else '')) for i in range(size)],
            time_from_start=Duration(sec=times[k].sec, nanosec=times[k].nanosec))
        for field in ('velocities', 'accelerations', 'effort'):
            setattr(point, field, draw(st.one_of(
                st.just([]), st.lists(st.one_of(plausible(0.0, 0.5), any_float),
                                      min_size=n, max_size=n),
                st.lists(any_float, max_size=5))))
        msg.points.append(point)
    return msg


def trajectory_is_surely_invalid(msg: JointTrajectory) -> bool:
    """Apply a few of the contract's rejection rules, enough to classify most random messages."""
    names = list(msg.joint_names)
    if sorted(names) != sorted(JOINT_NAMES) or not msg.points:
        return True
    n = len(names)
    times = [time_to_seconds(p.time_from_start) for p in msg.points]
    if any(len(p.positions) != n for p in msg.points):
        return True
    if not all(math.isfinite(v) for p in msg.points for v in p.positions):
        return True
    if any(p.time_from_start.sec < 0 for p in msg.points):
        return True
    return any(b <= a for a, b in zip(times, times[1:]))


# ------------------------------------------------------------------------- direct harness
def _only(items: Sequence[Any], what: str) -> Any:
    assert len(items) == 1, f'expected one {what}, found {len(items)}'
    return items[0]


class DirectController:
    """A funnel_controller whose callbacks the test calls itself, on simulated time."""

    def __init__(self, context: Any, **overrides: Any) -> None:
        params = {'use_sim_time': True, 'autostart': True, **overrides}
        self.trigger = params.get('trigger', 'timer')
        self.node = FunnelControllerNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        subs = {s.topic_name: s.callback for s in self.node.subscriptions}
        self.set_clock_cb = subs['/clock']
        self.on_joints = self._guarded(subs['/joint_states'])
        self.on_pressures = self._guarded(subs['/cylinder_pressures'])
        self.on_trajectory = self._guarded(subs['/funnel_controller/joint_trajectory'])
        self.on_estop = self._guarded(subs['/emergency_stop'])
        timers = list(self.node.timers)
        self._tick = self._guarded(_only([t for t in timers if t.timer_period_ns == 10_000_000],
                                         '10 ms timer').callback)
        self._diag_timer = _only([t for t in timers if t.timer_period_ns == 1_000_000_000],
                                 '1 s timer').callback
        self._reset = self._guarded(_only([s for s in self.node.services
                                           if s.srv_type is Trigger], 'Trigger service').callback)
        self.commands: list[list[float]] = []
        #: per command: the node reported ERROR before it and still after the callback
        self.in_fault: list[bool] = []
        self.status: list[tuple[int, str, dict[str, str]]] = []
        pubs = {p.topic_name: p for p in self.node.publishers}
        pubs['/valve_voltages'].publish = self._record_command
        pubs['/diagnostics'].publish = self._record_status
        self.last_tick_t: float | None = None
        self.t = T_START - DT
        self.set_clock(self.t)

    def _guarded(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Return the callback wrapped as the executor calls it.

        Marks the commands it published while the node reported ERROR before and after (a reset or
        a new trajectory clears a fault in one callback and reports OK after its first command).
        """
        def call(*args: Any) -> Any:
            n = len(self.commands)
            result = callback(*args)          # an exception fails the example
            if self.level != Level.ERROR:
                self.in_fault[n:] = [False] * (len(self.commands) - n)
            return result
        return call

    def _record_command(self, msg: Float64MultiArray) -> None:
        u = list(msg.data)
        assert len(u) == 3 and all(math.isfinite(v) and abs(v) <= U_MAX_V for v in u), u
        self.commands.append(u)
        self.in_fault.append(self.level == Level.ERROR)

    def _record_status(self, msg: DiagnosticArray) -> None:
        """Record the control task's status ('funnel_controller: control').

        With the values of every task the message carries.
        """
        s = _only([s for s in msg.status if status_source(s.name)[1] == 'control'],
                  'control status')
        values = {kv.key: kv.value for status in msg.status for kv in status.values}
        self.status.append((s.level[0], s.message, values))

    @property
    def level(self) -> int:
        return self.status[-1][0] if self.status else Level.WARN

    def set_clock(self, t: float) -> None:
        self.t = t
        self.set_clock_cb(Clock(clock=seconds_to_time(t)))

    def tick(self, n: int = 1, inputs: bool = True) -> None:
        """N control periods, with valid fresh inputs before each unless ``inputs`` is False."""
        for _ in range(n):
            self.set_clock(round(self.t + DT, 9))
            if inputs:
                self.valid_inputs()
            self.tick_only()

    def tick_only(self) -> None:
        self.last_tick_t = self.t
        self._tick()

    def valid_inputs(self) -> None:
        self.on_joints(joint_state_msg(self.t, Q0))
        self.on_pressures(float_array_msg(P0, PRESSURE_LABELS))

    def reset(self) -> Trigger.Response:
        return self._reset(Trigger.Request(), Trigger.Response())

    def fresh_status(self) -> tuple[int, str, dict[str, str]]:
        self._diag_timer()
        return self.status[-1]

    def run(self) -> None:
        """Bring the node to RUNNING (holding Q0) and check that it got there."""
        self.tick(3)
        level, message, values = self.fresh_status()
        assert (level, values['state']) == (Level.OK, 'RUNNING'), message

    def assert_no_internal_error(self) -> None:
        for _, message, values in self.status:
            assert 'error in' not in message and 'error in' not in values.get('fault', ''), message

    def assert_zero_while_in_fault(self) -> None:
        for u, fault in zip(self.commands, self.in_fault):
            if fault:
                assert u == [0.0, 0.0, 0.0], u

    def assert_recovers(self) -> None:
        """Check valid inputs, e-stop released and ~/reset: RUNNING again with a finite command.

        After a rejected sample ~/reset needs monitor.reset_valid_samples (3) valid ones in a row;
        a valid pose far from the last accepted one (the first sample ever was elsewhere) is first
        taken as the new reference after monitor.pose_confirm_samples (3) agreeing ones: so six
        periods of valid inputs come first.
        """
        self.on_estop(Bool(data=False))
        self.tick(6)
        response = self.reset()
        assert response.success, response.message
        n = len(self.commands)
        self.tick(2)
        level, message, values = self.fresh_status()
        assert (level, values['state']) == (Level.OK, 'RUNNING'), message
        if self.trigger == 'timer':
            assert len(self.commands) == n + 2
        else:
            # a tick's step runs on the next period's sample: the second tick's step is
            # still waiting, and the first sample runs a step a tick before ~/reset armed
            assert n + 1 <= len(self.commands) <= n + 2

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture
def controller(context: Any) -> Iterator[Callable[..., DirectController]]:
    made: list[DirectController] = []

    def make(**overrides: Any) -> DirectController:
        while made:                    # one per example: destroy the previous one
            made.pop().close()
        c = DirectController(context, **overrides)
        made.append(c)
        return c
    yield make
    for c in made:
        c.close()


# ------------------------------------------------------------------------- controller
@fuzz_settings(50)
@given(msg=joint_states())
def test_joint_states_are_validated_and_bad_ones_fail_safe(
        controller: Callable[..., DirectController], count: Callable[[], None],
        msg: JointState) -> None:
    count()
    c = controller()
    c.run()
    n = len(c.commands)
    valid = joint_state_is_valid(msg)
    hypothesis.event('valid' if valid else 'invalid')
    c.on_joints(msg)
    # malformed: 0 V at once (in the callback, not at the next tick) and a fault naming
    # the topic. Well-formed: the node may still reject it (plausibility rules, the
    # sample's age), the same way; or take it without publishing anything.
    rejected = c.commands[n:] == [[0.0, 0.0, 0.0]]
    assert rejected or (valid and c.commands[n:] == []), (valid, c.commands[n:])
    if rejected:
        level, message, _ = c.status[-1]
        assert level == Level.ERROR and '/joint_states' in message, message
    hypothesis.event('rejected at once' if rejected else 'taken')
    for _ in range(3):                 # the controller acts on (or rejects) that sample
        c.set_clock(round(c.t + DT, 9))
        c.on_joints(msg)
        c.on_pressures(float_array_msg(P0, PRESSURE_LABELS))
        c.tick_only()
    if rejected:                        # latched: 0 V from then on
        assert all(u == [0.0, 0.0, 0.0] for u in c.commands[n:])
    c.assert_zero_while_in_fault()
    c.assert_no_internal_error()
    c.assert_recovers()


@fuzz_settings(40)
@given(msg=pressure_messages())
def test_pressures_are_validated_and_bad_ones_fail_safe(
        controller: Callable[..., DirectController], count: Callable[[], None],
        msg: Float64MultiArray) -> None:
    count()
    c = controller()
    c.run()
    n = len(c.commands)
    valid = pressures_are_valid(msg)
    hypothesis.event('valid' if valid else 'invalid')
    c.on_pressures(msg)
    rejected = c.commands[n:] == [[0.0, 0.0, 0.0]]       # as for the joint states
    assert rejected or (valid and c.commands[n:] == []), (valid, c.commands[n:])
    if rejected:
        level, message, _ = c.status[-1]
        assert level == Level.ERROR and '/cylinder_pressures' in message, message
    hypothesis.event('rejected at once' if rejected else 'taken')
    for _ in range(3):
        c.set_clock(round(c.t + DT, 9))
        c.on_joints(joint_state_msg(c.t, Q0))
        c.on_pressures(msg)
        c.tick_only()
    if rejected:
        assert all(u == [0.0, 0.0, 0.0] for u in c.commands[n:])
    c.assert_zero_while_in_fault()
    c.assert_no_internal_error()
    c.assert_recovers()


@fuzz_settings(30)
@given(msg=trajectories())
def test_trajectories_are_rejected_or_run_never_crash(
        controller: Callable[..., DirectController], count: Callable[[], None],
        msg: JointTrajectory) -> None:
    count()
    c = controller()
    c.run()
    before = int(c.fresh_status()[2]['rejected_messages'])
    c.on_trajectory(msg)
    level, message, values = c.fresh_status()
    rejected = int(values['rejected_messages']) > before
    hypothesis.event('rejected' if rejected else 'accepted')
    # a bad trajectory is rejected and the running one goes on: no fault, no crash
    assert level == Level.OK and values['state'] == 'RUNNING', message
    if trajectory_is_surely_invalid(msg):
        assert rejected, msg
    c.tick(5)
    c.assert_zero_while_in_fault()
    c.assert_no_internal_error()
    c.assert_recovers()


estop_events = st.lists(st.one_of(st.booleans(), st.just('tick'), st.just('reset')),
                        min_size=1, max_size=20)


@fuzz_settings(25)
@given(events=estop_events)
def test_emergency_stop_latches_zero_volts_until_reset(
        controller: Callable[..., DirectController], count: Callable[[], None],
        events: list[bool | str]) -> None:
    count()
    c = controller()
    c.run()
    latched, pressed = False, False
    for event in events:
        n = len(c.commands)
        if event == 'tick':
            c.tick()
        elif event == 'reset':
            response = c.reset()
            assert response.success == (not pressed), response.message
            if response.success:
                latched = False
        else:
            pressed = bool(event)
            c.on_estop(Bool(data=pressed))
            if pressed:
                latched = True
                assert c.commands[n:] == [[0.0, 0.0, 0.0]]     # at once
        if latched:
            assert all(u == [0.0, 0.0, 0.0] for u in c.commands[n:])
    c.assert_zero_while_in_fault()
    c.assert_recovers()


EVENTS = st.one_of(
    st.tuples(st.just('joints'), joint_states()),
    st.tuples(st.just('valid_joints'), st.floats(-0.01, 0.01)),
    st.tuples(st.just('pressures'), pressure_messages()),
    # only invalid ones: a valid trajectory may lawfully end a fault
    st.tuples(st.just('trajectory'), trajectories().filter(trajectory_is_surely_invalid)),
    st.tuples(st.just('estop'), st.booleans()),
    # the controller's clock advances by this much (s), then it ticks
    st.tuples(st.just('tick'), st.sampled_from([0.0, 0.001, 0.01, 0.01, 0.01, 0.02, 0.06, 0.3])),
    # a burst: this many sensor messages at 1 kHz of simulated time, a tick every 10
    st.tuples(st.just('burst'), st.integers(1, 60)),
    # stamps from the past, repeated, from the future; the samples themselves valid
    st.tuples(st.just('stamp'), st.sampled_from([-1.0, -DT, 0.0, 0.0, -1e-9, 1e6])),
    st.tuples(st.just('clock_back'), st.sampled_from([1e-3, 5.0])),
)


@fuzz_settings(30)
@given(events=st.lists(EVENTS, min_size=1, max_size=25), start=st.booleans(),
       trigger=st.sampled_from(['timer', 'samples']))
def test_random_event_sequences_never_move_on_bad_data(
        controller: Callable[..., DirectController], count: Callable[[], None],
        events: list[tuple[str, Any]], start: bool, trigger: str) -> None:
    """Any interleaving of inputs, ticks, bursts, e-stops and clock jumps.

    From WAITING (``start`` False) or from RUNNING; with either step trigger (samples: the step
    runs inside the /joint_states or /cylinder_pressures callback).
    """
    count()
    c = controller(trigger=trigger)
    if start:
        c.run()
    tainted = False        # an invalid input, an e-stop or a clock jump has come
    for kind, value in events:
        n = len(c.commands)
        if kind == 'joints':
            tainted |= not joint_state_is_valid(value)
            c.on_joints(value)
        elif kind == 'valid_joints':
            c.on_joints(joint_state_msg(c.t, Q0 + value))
            c.on_pressures(float_array_msg(P0, PRESSURE_LABELS))
        elif kind == 'pressures':
            tainted |= not pressures_are_valid(value)
            c.on_pressures(value)
        elif kind == 'trajectory':
            c.on_trajectory(value)
        elif kind == 'estop':
            tainted |= value
            c.on_estop(Bool(data=value))
        elif kind == 'tick':
            c.set_clock(round(c.t + value, 9))
            c.tick_only()
        elif kind == 'burst':
            rng = np.random.default_rng(value)
            for k in range(value):
                c.set_clock(round(c.t + 0.001, 9))
                c.on_joints(joint_state_msg(c.t, Q0 + rng.normal(0.0, 1e-4, 3)))
                c.on_pressures(float_array_msg(P0 + rng.normal(0.0, 2e4, 6), PRESSURE_LABELS))
                if k % 10 == 9:
                    c.tick_only()
        elif kind == 'stamp':
            c.on_joints(joint_state_msg(c.t + value, Q0))
        elif kind == 'clock_back':
            c.set_clock(round(c.t - value, 9))
            # a jump back from the last tick's time: the node sees it at this tick
            tainted |= c.last_tick_t is not None and c.t < c.last_tick_t
            c.tick_only()
        if tainted:
            assert all(u == [0.0, 0.0, 0.0] for u in c.commands[n:]), (kind, c.commands[n:])
    c.assert_zero_while_in_fault()
    c.assert_no_internal_error()
    c.assert_recovers()


def test_waiting_node_commands_zero_volts_on_partial_or_bad_inputs(
        controller: Callable[..., DirectController]) -> None:
    c = controller()
    for _ in range(5):
        c.set_clock(round(c.t + DT, 9))
        c.on_joints(joint_state_msg(c.t, [NAN, 0.0, 0.0]))
        c.tick_only()
        c.on_joints(joint_state_msg(c.t, Q0))       # pressures never come
        c.tick_only()
    assert c.commands and all(u == [0.0, 0.0, 0.0] for u in c.commands)
    assert c.fresh_status()[2]['state'] in ('WAITING', 'FAULT')


# ------------------------------------------------------------------------- plant
class DirectPlant:
    """A plant_sim whose callbacks the test calls, 100 times faster than real time.

    It simulates on its own clock, so every timer call advances the simulation.
    """

    def __init__(self, context: Any) -> None:
        self.node = PlantSimNode(context=context, parameter_overrides=[
            Parameter('publish_clock', value=True), Parameter('realtime_factor', value=100.0)])
        self.on_command = _only([s for s in self.node.subscriptions
                                 if s.topic_name == '/valve_voltages'], 'subscription').callback
        timers = list(self.node.timers)
        self._advance = _only([t for t in timers if t.timer_period_ns == 1_000_000],
                              '1 ms timer').callback
        self._diag_timer = _only([t for t in timers if t.timer_period_ns == 1_000_000_000],
                                 '1 s timer').callback
        self.status: list[tuple[int, str, dict[str, str]]] = []
        self.samples = 0
        pubs = {p.topic_name: p for p in self.node.publishers}
        for topic in ('/joint_states', '/plant_sim/true_joint_states'):
            pubs[topic].publish = self._record_joint_state
        pubs['/cylinder_pressures'].publish = self._record_pressures
        pubs['/diagnostics'].publish = self._record_status
        pubs['/clock'].publish = lambda msg: None

    def _record_joint_state(self, msg: JointState) -> None:
        values = [*msg.position, *msg.velocity]
        assert len(msg.position) == 3 and all(math.isfinite(v) for v in values), values
        self.samples += 1

    def _record_pressures(self, msg: Float64MultiArray) -> None:
        assert len(msg.data) == 6 and all(math.isfinite(v) for v in msg.data), msg.data

    def _record_status(self, msg: DiagnosticArray) -> None:
        s = _only(msg.status, 'status')
        self.status.append((s.level[0], s.message, {kv.key: kv.value for kv in s.values}))

    def advance(self) -> dict[str, str]:
        """Simulate at least one sensor period; return fresh diagnostic values."""
        self._diag_timer()
        t0 = float(self.status[-1][2]['sim_time_s'])
        deadline = time.monotonic() + 5.0
        while True:
            time.sleep(1e-4)
            self._advance()
            self._diag_timer()
            level, message, values = self.status[-1]
            assert level != Level.ERROR, message
            if float(values['sim_time_s']) > t0:
                return values
            assert time.monotonic() < deadline, 'the plant does not advance'


@fuzz_settings(30)
@given(messages=st.lists(st.one_of(
    st.builds(Float64MultiArray, data=st.lists(st.one_of(plausible(0.0, 12.0), any_float),
                                               min_size=3, max_size=3)),
    st.builds(Float64MultiArray, data=st.lists(any_float, max_size=7))), min_size=1, max_size=8))
def test_plant_applies_zero_volts_on_bad_commands_and_stays_finite(
        context: Any, count: Callable[[], None], messages: list[Float64MultiArray]) -> None:
    count()
    plant = DirectPlant(context)
    try:
        for msg in messages:
            plant.on_command(msg)
            values = plant.advance()
            applied = np.array([float(v) for v in values['valve_voltages_V'].strip('[]')
                                .split(',')])
            valid = len(msg.data) == 3 and all(math.isfinite(v) for v in msg.data)
            expected = np.clip(msg.data, -U_MAX_V, U_MAX_V) if valid else np.zeros(3)
            np.testing.assert_allclose(applied, expected, atol=6e-4)
            assert values['command_age_s'] != 'none'
        assert plant.samples > 0
    finally:
        plant.node.destroy_node()


def test_a_flood_of_bad_messages_publishes_one_zero_command_not_one_each(
        controller: Callable[..., DirectController]) -> None:
    """The first bad message fails safe at once (0 V).

    The next 50, already in FAULT, publish nothing more; the ticks then keep 0 V at rate_hz. An
    e-stop press publishes 0 V at once even in FAULT.
    """
    c = controller()
    c.run()
    n = len(c.commands)
    for k in range(51):
        c.on_joints(joint_state_msg(c.t, [NAN, 0.0, 0.0]))
        c.on_pressures(float_array_msg([NAN] * 6, PRESSURE_LABELS))
    assert c.commands[n:] == [[0.0, 0.0, 0.0]]
    for _ in range(3):
        c.set_clock(round(c.t + DT, 9))
        c.tick_only()
    assert c.commands[n:] == [[0.0, 0.0, 0.0]] * 4
    c.on_estop(Bool(data=True))
    assert c.commands[n:] == [[0.0, 0.0, 0.0]] * 5
