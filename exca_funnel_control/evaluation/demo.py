# SPDX-License-Identifier: Apache-2.0
r"""The hardware-in-the-loop demo: ``plant_sim`` and ``funnel_controller`` over DDS.

``exca_eval demo`` (``bash scripts/demo.sh`` on a fresh machine) runs the leveling
evaluation of ``exca_eval run`` with the two nodes as separate processes:

1. start ``funnel_controller``, then (once it reports on /diagnostics) ``plant_sim``: the
   installed console scripts with the shipped ``--params-file`` configs plus an override
   file each (written to ``<out>/params/``), in their own ROS domain, loopback discovery
   only, a temporary ``ROS_LOG_DIR``; the demo's own node (private ``rclpy.Context``)
   subscribes to every topic of the contract;
2. wait until the controller's /diagnostics says "holding position" and the plant's
   noise-free states arrive; send a one-point trajectory back to the pass's start pose
   (the plant sat at 0 V, leaking down a little, until the controller took over: the
   in-process run starts at rest there) and let it settle (``min_hold_s``);
3. publish the leveling ``trajectory_msgs/JointTrajectory`` on
   ``/funnel_controller/joint_trajectory``: :meth:`LevelingPass.waypoints` (positions,
   velocities, accelerations of the three joints every ``waypoint_dt_s``),
   ``header.stamp`` = its start time :math:`t_s` on the controller's clock, sent
   ``LEAD_S`` before :math:`t_s` (the controller restarts its funnel on receipt: so the
   funnel time is the in-process one to within ``LEAD_S``, and the reference is the
   leveling pass exactly from :math:`t_s` on);
4. record for the trajectory's duration plus a margin, then stop both with SIGINT (the
   plant first) and check that they exit with 0 and leave none of their Fast DDS
   shared-memory files;
5. compute the metrics of ``exca_eval run`` from ``/plant_sim/true_joint_states`` (the
   noise-free angles), print the Table 2 layout, write ``metrics.json``, ``table.md``, the
   figures of :mod:`exca_funnel_control.evaluation.report` and the rosbag2 (MCAP) recording
   ``run/``.

How the reference is sampled
----------------------------
For a true-state message stamped :math:`s` the error is

.. math:: e(s) = q_\mathrm{true}(s) - q_d(s - t_s),

with :math:`q_d` the same :class:`LevelingPass` evaluated analytically
(:meth:`LevelingPass.sample`), as ``closed_loop.evaluate`` does at every control step.
The stamps are the plant's sample times (system time at realtime factor 1, the
simulated ``/clock`` otherwise), the frame the controller's clock and :math:`t_s` live
in. Of the 200 Hz true states the one nearest to each 100 Hz control instant
:math:`t_s + k/100` (:math:`0 \le k < 100 D`, within 2.5 ms) is used, so that
``funnel_breaches`` counts control steps as in-process; C1's funnel :math:`F_1` is
evaluated at :math:`s - t_s` (``C1_F1``, funnel time 0 at the trajectory's start).
Valve travel and max |u| come from the /valve_voltages messages received in
:math:`[t_s, t_s + D)`.

The scenario's timed events
---------------------------
The shipped scenario files (``config/scenarios``) time their events from the plant's
start (the in-process run starts the reference there too). Here the plant first holds
while the nodes connect, so the demo writes a copy with every time shifted by the plant
time :math:`T_0` (``start_delay_s`` wall seconds after the plant's start, times the
realtime factor) and starts the trajectory exactly then: a step "at 3 s" comes 3 s into
the leveling pass, as in ``exca_eval run``. Position-triggered events
(``tip_x_below_m``) need no shift; a scenario without timed events (``nominal``) starts
as soon as the plant has settled. When the controller took over too late for
:math:`T_0` (Fast DDS now and then misses the first discovery announcements and waits
for the next round, seconds on a loaded machine) both nodes are started again, up to
``start_attempts`` times. On the system clock the plant's t = 0 is found from its
/diagnostics (``sim_time_s`` against the stamp). The plant runs the evaluation plant of
``exca_eval`` (:data:`~exca_funnel_control.evaluation.closed_loop.PLANT_DEVIATION`), given as
``deviation.*`` parameters.

Time
----
By default (``exca_eval demo``) the plant owns time: it publishes ``/clock`` at the
realtime factor (1.0: real time) and the controller follows it. With ``--wall-clock`` both
nodes run on the system clock (the plant paced by the steady clock), as against a real
bench; on a loaded 2-core machine the Python timers then jitter by 15-30 ms on about 8 %
of the steps, which C1 breaches on (docs/demo.md). Above 1.0, or with ``sim_time``, the
plant publishes ``/clock`` (``publish_clock``) and the controller and the demo's node run with
``use_sim_time``. The controller runs with ``stale_timeout`` 0.2 s instead of the
shipped 50 ms (``DEFAULT_STALE_TIMEOUT_S``: another process on a 2-core machine may hold
the CPU longer, a correct fail-safe but not what the demo is about). On simulated time it
and the plant's ``command_timeout`` are scaled by the factor, so that they allow the same
wall time for a late process.

The recording
-------------
``<out>/run/`` is a rosbag2 folder (``metadata.yaml``, version 9, and ``run.mcap``,
storage ``mcap``, CDR), written with ``rosbags``; ``ros2 bag info <out>/run`` and
``ros2 bag play`` read it. The demo's subscriptions are *raw* (``raw=True``): they hand
over the CDR bytes as they came off the wire, the bytes ``ros2 bag record`` stores,
without deserializing and serializing every message. (``rclpy.serialization.
serialize_message`` gives the same CDR but pads some messages, a JointState by 8 bytes,
which ``rosbags``' strict reader refuses.) A message's log time is its receive time on
the demo node's clock (simulated under ``/clock``, as ``ros2 bag record
--use-sim-time``).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
import yaml

from exca_funnel_control.evaluation import options as opt
from exca_funnel_control.evaluation.closed_loop import make_scenario, scenario_file, SCENARIOS
from exca_funnel_control.model.params import JOINT_LABELS

FloatArray = NDArray[np.float64]

EXECUTABLES = ('funnel_controller', 'plant_sim')
CONTROL_PERIOD_S = 0.01          # the controller's rate_hz 100 (config/funnel_controller.yaml)
#: wall time (s) the nodes' stale and command timeouts allow a late process on a loaded
#: 2-core machine; the shipped 50 ms stale_timeout would be a (correct) fail-safe there
#: but not what the demo shows
DEFAULT_STALE_TIMEOUT_S = 0.2
DEFAULT_COMMAND_TIMEOUT_S = 0.1  # the plant's own default
BAG_NAME = 'run'
#: wall seconds the trajectory is sent before its start at least: more than the
#: controller's min_blend_time (0.1 s) plus the delivery, so it blends into the first point
#: at the start
LEAD_S = 0.25
#: ... and at most (once the approach to the start pose is over)
SEND_AHEAD_S = 2.0
#: wall seconds the controller takes to bring the plant back to the pass's start pose
APPROACH_S = 0.5
DEFAULT_OUT = Path('out/demo')


class DemoError(RuntimeError):
    """The demo could not run (a node did not start, exited, or the timing failed)."""


# ---------------------------------------------------------------------------- options
@dataclass(frozen=True)
class DemoOptions:
    """What to run; every time in seconds.

    ``duration_s`` None: ``passes`` leveling passes (10 s each). ``start_delay_s``: wall
    time from the plant's start to the trajectory's start in a scenario with timed
    events; ``min_hold_s``: wall time the controller holds the plant before the
    trajectory starts. ``sim_time`` None: simulated time exactly when
    ``realtime_factor`` is not 1. ``domain_id`` None: ROS_DOMAIN_ID, else one from the
    PID. ``controller_params``: further parameters of ``funnel_controller`` (name ->
    value), over the shipped file and the demo's own overrides. ``commissioned``: first
    measure the plant's valve deadband over DDS (:func:`commission`) and start the
    controller with it (``measured_deadband_V``).
    """

    controller: str = 'C1'
    scenario: str = 'nominal'
    passes: int = 2
    duration_s: float | None = None
    realtime_factor: float = 1.0
    sim_time: bool | None = None
    seed: int = 0
    out: Path = DEFAULT_OUT
    record: bool = True
    figures: bool = True
    margin_s: float = 1.0
    start_delay_s: float = 4.0
    min_hold_s: float = 1.0
    start_attempts: int = 3
    waypoint_dt_s: float = 0.05
    stale_timeout_s: float = DEFAULT_STALE_TIMEOUT_S
    domain_id: int | None = None
    startup_timeout_s: float = 60.0
    quiet: bool = False
    controller_params: dict[str, Any] = field(default_factory=dict)
    commissioned: bool = False

    def __post_init__(self) -> None:
        from exca_funnel_control.control.factory import CONTROLLERS
        if self.controller not in CONTROLLERS:
            raise ValueError(f"--controller = {self.controller!r}: must be one of "
                             f"{', '.join(CONTROLLERS)}")
        if self.scenario not in SCENARIOS:
            raise ValueError(f"--scenario = {self.scenario!r}: must be one of "
                             f"{', '.join(SCENARIOS)}")
        if self.passes < 1:
            raise ValueError(f'--passes = {self.passes}: must be >= 1')
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s >= 0.5):
            raise ValueError(f'--duration = {self.duration_s!r}: must be >= 0.5 s')
        if not (math.isfinite(self.realtime_factor) and 0.1 <= self.realtime_factor <= 20.0):
            raise ValueError(f'--realtime-factor = {self.realtime_factor!r}: must be in '
                             '[0.1, 20]')
        if self.realtime_factor != 1.0 and self.sim_time is False:
            raise ValueError('a realtime factor other than 1 needs simulated time')
        if self.domain_id is not None and not 0 <= self.domain_id <= 232:
            raise ValueError(f'domain id {self.domain_id}: must be in 0..232')
        if self.out.exists() and not self.out.is_dir():
            raise ValueError(f'--out = {str(self.out)!r}: exists and is not a directory')

    @property
    def duration(self) -> float:
        """Seconds of leveling reference that are evaluated."""
        if self.duration_s is not None:
            return float(self.duration_s)
        from exca_funnel_control.reference.leveling import LevelingPass
        p = LevelingPass()
        return self.passes * 2.0 * (p.dwell_s + p.stroke_s)

    @property
    def uses_sim_time(self) -> bool:
        return self.realtime_factor != 1.0 if self.sim_time is None else bool(self.sim_time)

    @property
    def time_scale(self) -> float:
        """Simulated seconds per wall second on the nodes' clocks."""
        return self.realtime_factor if self.uses_sim_time else 1.0


# ---------------------------------------------------------------------------- set-up files
def _plant_deviation() -> dict[str, Any]:
    """``exca_eval``'s evaluation plant as the plant node's ``deviation.*`` parameters."""
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    out: dict[str, Any] = {}
    for name, value in dataclasses.asdict(PLANT_DEVIATION).items():
        if value is None:          # unset = the nominal value; a parameter file has no None
            continue
        out[name] = [float(v) for v in value] if isinstance(value, (tuple, list)) else float(value)
    return out


def shifted_scenario(name: str, shift_s: float) -> dict[str, Any] | None:
    """Return the shipped scenario file of ``name`` with every event time moved by ``shift_s``.

    None for a scenario without events (``nominal``): the plant then runs none.
    """
    from exca_funnel_control.model.resources import config_path
    with open(config_path(scenario_file(name)), encoding='utf-8') as fh:
        data = yaml.safe_load(fh) or {}
    if not data.get('torque_steps') and not data.get('payloads'):
        return None
    for step in data.get('torque_steps', []):
        step['t_start_s'] = float(step['t_start_s']) + shift_s
    for load in data.get('payloads', []):
        if load.get('t_s') is not None:
            load['t_s'] = float(load['t_s']) + shift_s
    data.setdefault('name', name)
    return data


def _has_timed_events(name: str) -> bool:
    data = shifted_scenario(name, 0.0) or {}
    return bool(data.get('torque_steps')) or any(p.get('t_s') is not None
                                                 for p in data.get('payloads', []))


def _write_yaml(path: Path, data: Any, header: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(''.join(f'# {line}\n' for line in header.splitlines()))
        yaml.safe_dump(data, fh, sort_keys=False, default_flow_style=None)
    return path


@dataclass(frozen=True)
class _Plan:
    """Times and files fixed before anything starts."""

    duration_s: float
    t0_plant_s: float            # plant time at which the trajectory starts
    lead_s: float                # node-clock s the trajectory is sent before its start
    plant_params: Path
    controller_params: Path
    scenario_file: Path | None


def _plan(opts: DemoOptions, out: Path) -> _Plan:
    f = opts.time_scale
    t0 = round(opts.start_delay_s * f / CONTROL_PERIOD_S) * CONTROL_PERIOD_S
    params = out / 'params'
    scenario = shifted_scenario(opts.scenario, t0)
    shifted_file = None
    if scenario is not None:
        shifted_file = _write_yaml(
            params / f'scenario_{opts.scenario}.yaml', scenario,
            f'config/{scenario_file(opts.scenario)} with every event time shifted by '
            f'{t0:g} s,\nthe plant time at which the demo starts the leveling trajectory '
            '(exca_funnel_control/evaluation/demo.py).')
    plant = {'seed': int(opts.seed),
             'publish_clock': opts.uses_sim_time,
             'realtime_factor': float(opts.realtime_factor if opts.uses_sim_time else 1.0),
             'command_timeout': float(min(DEFAULT_COMMAND_TIMEOUT_S * f, 10.0)),
             'scenario_file': str(shifted_file.resolve()) if shifted_file else '',
             'deviation': _plant_deviation()}
    controller = {'controller': opts.controller,
                  'stale_timeout': float(min(opts.stale_timeout_s * f, 10.0)),
                  'use_sim_time': opts.uses_sim_time,
                  # a simulation arms the controller itself (a bench calls the transitions)
                  'autostart': True, **opts.controller_params}
    note = ("Overrides the demo layers over the shipped config/{}.yaml (--params-file twice).\n"
            "deviation: exca_eval's evaluation plant (closed_loop.PLANT_DEVIATION).")
    return _Plan(
        duration_s=opts.duration, t0_plant_s=t0, lead_s=LEAD_S * f,
        plant_params=_write_yaml(params / 'plant_sim.yaml',
                                 {'plant_sim': {'ros__parameters': plant}},
                                 note.format('plant_sim')),
        controller_params=_write_yaml(params / 'funnel_controller.yaml',
                                      {'funnel_controller': {'ros__parameters': controller}},
                                      note.format('funnel_controller').splitlines()[0]),
        scenario_file=shifted_file)


# ---------------------------------------------------------------------------- commissioning
def commission(opts: DemoOptions, plan: _Plan, argv: Callable[[str, Path], list[str]],
               env: dict[str, str], logs: Path, domain: int) -> dict[str, Any]:
    """Return the bench's commissioning step over DDS.

    The ramp test of ``exca_eval deadband --ros`` against a ``plant_sim`` of its own, before the
    run.

    The plant is the run's (same deviation and seed), with an empty bucket and no scenario
    (a sandbag landing in the middle of a ramp would spoil the test). It is stopped with
    SIGINT afterwards; the run then starts a fresh one. Returns what the demo's
    ``metrics.json`` keeps under ``demo.commissioning``; raises DemoError if the test did
    not end with an estimate for every valve.
    """
    from exca_funnel_control.evaluation.deadband_id import mean_estimate, RampSettings
    from exca_funnel_control.evaluation.identify import run_on_bus

    with open(plan.plant_params, encoding='utf-8') as fh:
        params = yaml.safe_load(fh)
    params['plant_sim']['ros__parameters']['scenario_file'] = ''
    plant_file = _write_yaml(plan.plant_params.with_name('plant_sim_commissioning.yaml'), params,
                             "The run's plant_sim parameters without the scenario: the plant the "
                             "ramp test\nmeasures before the run "
                             "(exca_funnel_control/evaluation/demo.py).")
    t0 = time.monotonic()
    child = _Child('plant_sim', argv('plant_sim', plant_file), env,
                   logs / 'plant_sim_commissioning.log')
    try:
        test = run_on_bus(RampSettings(), start_timeout_s=opts.startup_timeout_s,
                          log=lambda m: _say(opts, f'demo: commissioning: {m}'),
                          domain_id=domain)
        child.note_shm()
    finally:
        _stop_all([child], env)
    estimate = mean_estimate(test)
    estimates = test.estimates()
    missing = [k for k, e in estimates.items() if e['deadband_estimate_V'] is None]
    if test.aborted is not None or estimate is None or missing:
        why = (f'stopped: {test.aborted}' if test.aborted is not None
               else f"found no breakaway on {', '.join(missing)}")
        raise DemoError(f'commissioning: the ramp test {why}\n{child.tail()}')
    if child.returncode != 0:
        raise DemoError(f'commissioning: plant_sim exited with {child.returncode}\n{child.tail()}')
    return {'deadband_V': estimate,
            'estimates_V': {k: e['deadband_estimate_V'] for k, e in estimates.items()},
            'plant_deadband_V': _plant_deviation().get('deadband_V'),
            'wall_s': time.monotonic() - t0, 'shm_left_behind': left_behind(child.shm)}


# ---------------------------------------------------------------------------- processes
def find_executable(name: str) -> Path:
    """Return the installed console script ``name``.

    On PATH, else next to this Python, else in ``<prefix>/lib/exca_funnel_control`` (where the
    editable install of scripts/bootstrap.sh and colcon put the executables, the layout ``ros2
    run`` expects).
    """
    found = shutil.which(name)
    if found:
        return Path(found)
    places = [Path(sys.executable).parent, Path(sys.prefix) / 'lib' / 'exca_funnel_control']
    for place in places:
        candidate = place / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise DemoError(f"executable {name!r} not found on PATH nor in "
                    f"{', '.join(str(p) for p in places)}: install the package "
                    "(bash scripts/bootstrap.sh) and source scripts/env.sh")


def default_domain_id() -> int:
    """ROS_DOMAIN_ID if set (scripts/env.sh sets one per shell), else 1..101 from the PID."""
    value = os.environ.get('ROS_DOMAIN_ID', '').strip()
    return int(value) if value else os.getpid() % 101 + 1


def shm_files(pid: int) -> dict[str, int]:
    """Fast DDS shared-memory files process ``pid`` has mapped or open: path -> inode."""
    paths: set[str] = set()
    try:
        with open(f'/proc/{pid}/maps', encoding='utf-8') as fh:
            paths.update(line.split()[5] for line in fh if ' /dev/shm/' in line)
        fds = list(Path(f'/proc/{pid}/fd').iterdir())
    except OSError:
        return {}
    for fd in fds:
        try:
            paths.add(os.readlink(fd))
        except OSError:
            continue
    found = {}
    for path in paths:
        if path.startswith('/dev/shm/') and 'fastrtps_' in path:
            try:
                found[path] = os.stat(path).st_ino
            except FileNotFoundError:
                continue
    return found


def left_behind(files: dict[str, int]) -> list[str]:
    """Those of ``files`` that still exist as the same file (not re-created since)."""
    left = []
    for path, inode in files.items():
        try:
            if os.stat(path).st_ino == inode:
                left.append(path)
        except FileNotFoundError:
            continue
    return sorted(left)


class _Child:
    """One node process, its log file and what it had in /dev/shm."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], log: Path) -> None:
        self.name, self.log = name, log
        self._fh = open(log, 'w', encoding='utf-8')
        self.proc = subprocess.Popen(argv, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        self.shm: dict[str, int] = {}
        self.returncode: int | None = None

    def check_alive(self) -> None:
        if self.proc.poll() is not None:
            raise DemoError(f'{self.name} exited with {self.proc.returncode}:\n{self.tail()}')

    def tail(self, lines: int = 15) -> str:
        if not self._fh.closed:         # closed once the process has been waited for
            self._fh.flush()
        try:
            text = self.log.read_text(encoding='utf-8', errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])

    def note_shm(self) -> None:
        if self.proc.poll() is None:
            self.shm.update(shm_files(self.proc.pid))

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float = 15.0) -> bool:
        """Wait for the exit; SIGKILL after ``timeout_s``. True if it had to be killed."""
        killed = False
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
            killed = True
        self.returncode = self.proc.returncode
        self._fh.close()
        return killed


def _stop_all(children: Sequence[_Child], env: dict[str, str]) -> None:
    """SIGINT to each child in turn, the plant first; ``fastdds shm clean`` after a SIGKILL.

    The plant first: the controller then receives nothing more (on the simulated clock not
    even /clock) when its own SIGINT comes, and stops with nothing left to do.
    """
    killed = False
    for child in sorted(children, key=lambda c: c.name != 'plant_sim'):
        child.interrupt()
        killed |= child.wait()
    if killed:
        fastdds_shm_clean(env)


def fastdds_shm_clean(env: dict[str, str]) -> None:
    """After a SIGKILL: remove the shared memory Fast DDS could not clean itself."""
    exe = shutil.which('fastdds') or str(Path(sys.executable).with_name('fastdds'))
    try:
        subprocess.run([exe, 'shm', 'clean'], env=env, capture_output=True, timeout=30,
                       check=False)
    except (OSError, subprocess.TimeoutExpired):
        pass


def stop_process(proc: subprocess.Popen, env: dict[str, str]) -> int | None:
    """Stop a node process: SIGINT, then SIGKILL if it is still running after 15 s.

    After a SIGKILL, :func:`fastdds_shm_clean`. Returns its exit code.
    """
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
            fastdds_shm_clean(env)
    return proc.returncode


# ---------------------------------------------------------------------------- recorder
def _signal_topics() -> list[str]:
    from exca_funnel_control.ros.controller_node import SIGNAL_TOPICS
    return ['reference', *SIGNAL_TOPICS, 'step_compute_time']


def recorded_topics(sim_time: bool) -> dict[str, type]:
    """Topic -> message class the demo records."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory
    topics: dict[str, type] = {
        '/joint_states': JointState, '/cylinder_pressures': Float64MultiArray,
        '/valve_voltages': Float64MultiArray, '/plant_sim/true_joint_states': JointState,
        '/diagnostics': DiagnosticArray, '/funnel_controller/joint_trajectory': JointTrajectory}
    for name in _signal_topics():
        cls = Float64 if name == 'step_compute_time' else JointState
        topics[f'/funnel_controller/{name}'] = cls
    if sim_time:
        topics['/clock'] = Clock
    return topics


def ros_type_name(cls: type) -> str:
    """``sensor_msgs/msg/JointState`` for the class ``sensor_msgs.msg.JointState``."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


@dataclass
class _Status:
    level: int
    message: str
    values: dict[str, str]
    stamp_s: float


class Recorder:
    """The demo's node: raw subscriptions to every topic, the trajectory publisher.

    Keeps every message as (topic, receive time ns on the node clock, CDR bytes); parses
    only the true joint states (to follow the run) and /diagnostics.
    """

    def __init__(self, domain_id: int, sim_time: bool, keep_all: bool) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from trajectory_msgs.msg import JointTrajectory

        from exca_funnel_control.ros.common import RELIABLE_QOS

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('exca_demo_recorder', context=self.context,
                         parameter_overrides=[Parameter('use_sim_time', value=sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.topics = recorded_topics(sim_time)
        self.messages: list[tuple[str, int, bytes]] = []
        self.counts = dict.fromkeys(self.topics, 0)
        # true states: stamp (s), q (rad), qd (rad/s), monotonic receive time (s)
        self.true_t: list[float] = []
        self.true_q: list[list[float]] = []
        self.true_qd: list[list[float]] = []
        self.true_wall: list[float] = []
        self.status: dict[str, _Status] = {}
        self.history: dict[str, list[_Status]] = {}
        self._keep_all = keep_all
        # reliable, deep: match the nodes' reliable publishers and keep up with bursts
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        for topic, cls in self.topics.items():
            self.node.create_subscription(cls, topic, self._callback(topic), qos, raw=True)
        self.trajectory_pub = self.node.create_publisher(
            JointTrajectory, '/funnel_controller/joint_trajectory', RELIABLE_QOS)

    _ANALYSED = ('/valve_voltages', '/funnel_controller/nn_estimates',
                 '/funnel_controller/joint_trajectory')

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        from rclpy.serialization import deserialize_message

        from exca_funnel_control.ros.reporter import status_source
        cls = self.topics[topic]
        keep = self._keep_all or topic in self._ANALYSED

        def on_message(data: bytes) -> None:
            t_ns = self.node.get_clock().now().nanoseconds
            self.counts[topic] += 1
            if keep:
                self.messages.append((topic, t_ns, data))
            if topic == '/plant_sim/true_joint_states':
                msg = deserialize_message(data, cls)
                self.true_t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                self.true_q.append(list(msg.position))
                self.true_qd.append(list(msg.velocity))
                self.true_wall.append(time.monotonic())
            elif topic == '/diagnostics':
                msg = deserialize_message(data, cls)
                stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                for s in msg.status:
                    # keyed by node: funnel_controller's control task is its state
                    # ("<fqn>: control"); its inputs and timing tasks are details
                    node, task = status_source(s.name)
                    if task not in ('', 'control'):
                        continue
                    st = _Status(s.level[0] if isinstance(s.level, bytes) else int(s.level),
                                 s.message, {kv.key: kv.value for kv in s.values}, stamp)
                    self.status[node] = st
                    self.history.setdefault(node, []).append(st)
        return on_message

    def clear(self) -> None:
        """Forget everything received (before a new start of the nodes)."""
        self.messages.clear()
        self.counts = dict.fromkeys(self.topics, 0)
        for rows in (self.true_t, self.true_q, self.true_qd, self.true_wall):
            rows.clear()
        self.status.clear()
        self.history.clear()

    def first(self, node: str, level: int, message: str) -> _Status | None:
        """Return the first status of ``node`` with this level and message received, or None."""
        return next((s for s in self.history.get(node, [])
                     if s.level == level and s.message == message), None)

    def spin_until(self, done: Callable[[], bool], timeout_s: float, what: str,
                   alive: Callable[[], None]) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            alive()
            if time.monotonic() > deadline:
                status = {k: (v.level, v.message) for k, v in self.status.items()}
                raise DemoError(f'timed out after {timeout_s:g} s waiting for {what}; '
                                f'status: {status}')
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


# ---------------------------------------------------------------------------- the run
@dataclass
class DemoResult:
    """What :func:`run_demo` measured and wrote."""

    record: dict[str, Any]
    table: str
    out: Path
    files: list[Path]
    exit_codes: dict[str, int | None]
    left_behind: dict[str, list[str]]
    fault: str | None
    t_start_s: float
    timings_s: dict[str, float]
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return (all(c == 0 for c in self.exit_codes.values()) and self.fault is None
                and not any(self.left_behind.values()))


def _say(opts: DemoOptions, text: str) -> None:
    if not opts.quiet:
        print(text, flush=True)


def _plant_origin(rec: Recorder) -> float | None:
    """Wall-clock mode: system time (s) of the plant's simulated t = 0.

    Each of the plant's /diagnostics carries its simulated time (``sim_time_s``, a
    multiple of the 5 ms sensor period, so printed exactly) and is stamped with the
    system time a little (<= one period) after it: the smallest difference is the origin.
    """
    diffs = [s.stamp_s - float(s.values['sim_time_s']) for s in rec.history.get('plant_sim', [])
             if 'sim_time_s' in s.values]
    return min(diffs) if diffs else None


def _start_nodes(rec: Recorder, opts: DemoOptions, plan: _Plan,
                 argv: Callable[[str, Path], list[str]], env: dict[str, str], logs: Path,
                 attempt: int) -> tuple[dict[str, _Child], float]:
    """Start the controller, then the plant; wait until the controller holds the plant.

    Returns the children and the plant's time origin in the stamps' frame (0 on the
    simulated clock, the system time of the plant's t = 0 otherwise).
    """
    sim = opts.uses_sim_time
    children: dict[str, _Child] = {}
    suffix = '' if attempt == 1 else f'.{attempt}'

    def alive() -> None:
        for child in children.values():
            child.check_alive()

    try:
        # the controller first: it waits for inputs, so the plant's wait at 0 V before the
        # controller takes over is only the discovery, not the controller's start-up
        children['funnel_controller'] = _Child(
            'funnel_controller', argv('funnel_controller', plan.controller_params), env,
            logs / f'funnel_controller{suffix}.log')
        rec.spin_until(lambda: 'funnel_controller' in rec.status, opts.startup_timeout_s,
                       "funnel_controller's first /diagnostics", alive)
        children['plant_sim'] = _Child('plant_sim', argv('plant_sim', plan.plant_params), env,
                                       logs / f'plant_sim{suffix}.log')
        rec.spin_until(lambda: (rec.first('funnel_controller', 0, 'holding position') is not None
                                and bool(rec.true_t)
                                and (sim or _plant_origin(rec) is not None)),
                       opts.startup_timeout_s, 'the controller holding the plant', alive)
        for child in children.values():
            child.note_shm()
    except BaseException:
        _stop_all(list(children.values()), env)
        raise
    origin = 0.0 if sim else _plant_origin(rec)
    assert origin is not None
    return children, origin


def run_demo(opts: DemoOptions) -> DemoResult:
    """Run the demo (module docstring); raises :class:`DemoError` if it cannot run."""
    from exca_funnel_control.model.resources import config_path
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_funnel_control.ros.common import joint_trajectory_msg

    t_begin = time.monotonic()
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    plan = _plan(opts, out)
    exes = {name: find_executable(name) for name in EXECUTABLES}
    domain = opts.domain_id if opts.domain_id is not None else default_domain_id()
    log_dir = Path(tempfile.mkdtemp(prefix='exca_demo_ros_log_'))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # the demo's own node too
    os.environ.setdefault('ROS_LOG_DIR', str(log_dir))
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE':
           'LOCALHOST', 'ROS_LOG_DIR': str(log_dir), 'PYTHONUNBUFFERED': '1'}
    logs = out / 'logs'
    logs.mkdir(exist_ok=True)
    for old in logs.glob('*.log'):
        old.unlink()
    sim = opts.uses_sim_time
    f = opts.time_scale
    _say(opts, f'demo: {opts.controller} on {opts.scenario}, {plan.duration_s:g} s of '
         f'leveling, seed {opts.seed}, ROS_DOMAIN_ID {domain}, '
         + (f'simulated time at {opts.realtime_factor:g}x' if sim else 'real time (system clock)'))

    def argv(name: str, extra: Path) -> list[str]:
        return [str(exes[name]), '--ros-args', '--params-file', str(config_path(f'{name}.yaml')),
                '--params-file', str(extra)]

    commissioning: dict[str, Any] | None = None
    if opts.commissioned:
        _say(opts, 'demo: commissioning: measuring the valve deadband over DDS (exca_eval '
             'deadband --ros) on a plant_sim of its own')
        commissioning = commission(opts, plan, argv, env, logs, domain)
        measured = round(float(commissioning['deadband_V']), 4)
        _say(opts, f"demo: commissioning: measured {measured:g} V in "
             f"{commissioning['wall_s']:.1f} s; funnel_controller gets measured_deadband_V:="
             f"{measured:g}")
        opts = dataclasses.replace(opts, controller_params={**opts.controller_params,
                                                            'measured_deadband_V': measured})
        plan = _plan(opts, out)
    rec = Recorder(domain, sim, keep_all=opts.record)
    started: list[_Child] = []       # every child of every attempt, for the checks at the end
    children: dict[str, _Child] = {}
    timings: dict[str, float] = {}
    fault: str | None = None
    restarts: list[str] = []
    t_start = approach_end = math.nan

    def alive() -> None:
        for child in children.values():
            child.check_alive()

    try:
        timed = _has_timed_events(opts.scenario)
        for attempt in range(1, opts.start_attempts + 1):
            children, origin = _start_nodes(rec, opts, plan, argv, env, logs, attempt)
            started += children.values()
            held = rec.first('funnel_controller', 0, 'holding position')
            assert held is not None
            takeover = held.stamp_s - origin        # plant time the controller took over
            # The plant sat at 0 V (leaking down a little) until the controller took over;
            # take it back to the pass's start pose, where the in-process run starts, and
            # let it settle there (min_hold_s) before the leveling begins.
            rec.spin_until(lambda: rec.trajectory_pub.get_subscription_count() >= 2, 10.0,
                           'the trajectory subscription', alive)
            rec.trajectory_pub.publish(joint_trajectory_msg(
                [APPROACH_S * f], [LevelingPass().q_start]))
            approach_end = rec.true_t[-1] + APPROACH_S * f
            # the pass goes out once the approach is over, and lead_s before its start
            earliest = max(held.stamp_s + opts.min_hold_s * f, approach_end + plan.lead_s)
            # a scenario with timed events must start at plant time T0 (its events were
            # shifted for it); one without starts as soon as the plant has settled
            t_start = origin + plan.t0_plant_s if timed else earliest
            if t_start >= earliest:
                break
            if attempt == opts.start_attempts:
                raise DemoError(
                    f"the controller took over {takeover:.2f} s (plant time) after the plant "
                    f"started in {attempt} starts, too late for a trajectory start at "
                    f"{plan.t0_plant_s:g} s, for which the scenario's event times were "
                    "shifted: raise --start-delay")
            # Fast DDS sometimes misses the first discovery announcements and waits for
            # the next round (seconds, on a loaded machine): start both again
            restarts.append(f'the controller took over {takeover:.2f} s (plant time) after '
                            'the plant started')
            _say(opts, f"demo: {restarts[-1]} (slow discovery), too late for the "
                 f"scenario's events: starting both again")
            _stop_all(list(children.values()), env)
            rec.spin_for(0.5)       # what the stopped nodes sent is still queued: drop it
            rec.clear()
        timings['start_up'] = time.monotonic() - t_begin
        # Send the pass once the approach is over, up to SEND_AHEAD_S before its start. The
        # controller holds the start pose until the pass's stamp and starts its funnel there
        # (joint_trajectory.py), so sending early changes nothing; sending late does: this
        # process's recording can lag the plant by a second on a loaded machine, and a pass
        # that arrives after its start is blended into while it moves, or refused.
        send_at = max(approach_end, t_start - SEND_AHEAD_S * f)
        rec.spin_until(lambda: rec.true_t[-1] >= send_at,
                       (send_at - rec.true_t[-1]) / f * 2.0 + 10.0, "the trajectory's send time",
                       alive)
        ts, q, qd, qdd = LevelingPass().waypoints(plan.duration_s, opts.waypoint_dt_s)
        n_before = len(rec.history['funnel_controller'])
        rec.trajectory_pub.publish(joint_trajectory_msg(ts, q, qd, qdd, stamp_s=t_start))
        # accepted: the status turns from "holding position" (the approach is over by
        # now) to "following trajectory", published at once on the change. A refusal
        # leaves it holding and says why only in the controller's log: the error names it
        try:
            rec.spin_until(lambda: any(st.message == 'following trajectory' or st.level != 0
                                       for st in rec.history['funnel_controller'][n_before:]),
                           10.0, 'the controller to accept the trajectory', alive)
        except DemoError as exc:
            raise DemoError(f"{exc}\n{children['funnel_controller'].tail()}") from None
        if rec.status['funnel_controller'].level != 0:
            raise DemoError(f"controller: {rec.status['funnel_controller'].message}\n"
                            f"{children['funnel_controller'].tail()}")
        _say(opts, f"demo: both nodes up after {timings['start_up']:.1f} s wall, the controller "
             f"holding since plant time {takeover:.2f} s; trajectory of {len(ts)} points "
             f"starts at t = {t_start:.3f} s on the controller's clock")
        t_rec = time.monotonic()
        t_end = t_start + plan.duration_s + opts.margin_s
        wall_budget = (t_end - rec.true_t[-1]) / f * 3.0 + 30.0
        rec.spin_until(lambda: rec.true_t[-1] >= t_end, wall_budget, 'the end of the run', alive)
        timings['recording'] = time.monotonic() - t_rec
        for name in ('funnel_controller', 'plant_sim'):
            errors = [s.message for s in rec.history.get(name, []) if s.level == 2]
            if errors:
                fault = f'{name}: {errors[0]}'
                break
        for child in children.values():
            child.note_shm()
    finally:
        rec.close()          # first: nothing of the children's may stay mapped by the demo
        t_stop = time.monotonic()
        _stop_all(list(children.values()), env)
        timings['stop'] = time.monotonic() - t_stop
        shutil.rmtree(log_dir, ignore_errors=True)
    exit_codes = {c.name: c.returncode for c in children.values()}
    earlier = [f'{c.name} (start {i + 1}): {c.returncode}' for i, c in enumerate(started)
               if c not in children.values() and c.returncode != 0]
    leftovers: dict[str, list[str]] = {}
    for c in started:
        leftovers.setdefault(c.name, []).extend(left_behind(c.shm))

    t_an = time.monotonic()
    record, trace = analyse(rec, opts, plan.duration_s, t_start)
    record['demo'] = {
        'transport': 'DDS, two processes (plant_sim, funnel_controller)',
        'clock': f'simulated /clock at {opts.realtime_factor:g}x' if sim else 'system',
        'trajectory_start_s': t_start,
        'scenario_shift_s': plan.t0_plant_s if timed else None,
        'controller_takeover_plant_time_s': takeover,
        'reference_sampling': 'q_ref = LevelingPass().sample(stamp - trajectory_start_s) at '
                              'the /plant_sim/true_joint_states stamp nearest each 100 Hz '
                              'control instant',
        'samples': int(len(trace['t'])), 'exit_codes': exit_codes,
        'earlier_starts': restarts, 'earlier_exit_codes_not_0': earlier,
        'shm_left_behind': leftovers, 'fault': fault,
        'message_counts': dict(rec.counts), 'commissioning': commissioning}
    table = _table(record)
    files = write_outputs(out, record, trace, table, opts, rec)
    timings['outputs'] = time.monotonic() - t_an
    timings['total'] = time.monotonic() - t_begin
    return DemoResult(record, table, out, files, exit_codes, leftovers, fault, t_start, timings,
                      dict(rec.counts))


# ---------------------------------------------------------------------------- analysis
def _deserialized(rec: Recorder, topic: str) -> list[tuple[int, Any]]:
    from rclpy.serialization import deserialize_message
    cls = rec.topics[topic]
    return [(t, deserialize_message(data, cls)) for tp, t, data in rec.messages if tp == topic]


def select_control_instants(stamps: FloatArray, t_start: float, duration_s: float,
                            period_s: float = CONTROL_PERIOD_S) -> NDArray[np.int64]:
    """Return indices into sorted ``stamps`` (s) of the sample nearest each control instant.

    Control instants are ``t_start + k period_s`` for ``0 <= k < duration_s / period_s``;
    one without a sample within half a sensor period (2.5 ms) is left out.
    """
    n = int(round(duration_s / period_s))
    grid = t_start + period_s * np.arange(n)
    if stamps.size == 0:
        return np.zeros(0, dtype=np.int64)
    hi = np.clip(np.searchsorted(stamps, grid), 1, stamps.size - 1) if stamps.size > 1 else \
        np.zeros(n, dtype=np.int64)
    lo = np.maximum(hi - 1, 0)
    pick = np.where(np.abs(stamps[lo] - grid) <= np.abs(stamps[hi] - grid), lo, hi)
    ok = np.abs(stamps[pick] - grid) <= 0.0025 + 1e-6
    return np.unique(pick[ok])


def analyse(rec: Recorder, opts: DemoOptions, duration_s: float, t_start: float
            ) -> tuple[dict[str, Any], dict[str, FloatArray]]:
    """Return the metrics object and the trace dict of :mod:`report` from what was recorded."""
    from exca_funnel_control.control.backstepping import C1_F1
    from exca_funnel_control.evaluation.metrics import metrics_record
    from exca_funnel_control.reference.leveling import LevelingPass

    stamps = np.asarray(rec.true_t, dtype=float)
    order = np.argsort(stamps, kind='stable')
    stamps = stamps[order]
    q_all = np.asarray(rec.true_q, dtype=float).reshape(-1, 3)[order]
    wall_all = np.asarray(rec.true_wall, dtype=float)[order]
    idx = select_control_instants(stamps, t_start, duration_s)
    if idx.size < 2:
        raise DemoError(f"only {idx.size} true joint states in the run's window")
    tau = stamps[idx] - t_start                       # s since the trajectory's start
    leveling = LevelingPass()
    q = q_all[idx]
    q_ref = np.array([leveling.sample(float(x)).q for x in tau])
    err = q - q_ref
    F1 = np.array([C1_F1.bound(float(x))[0] for x in tau])
    # commands received during the window, by receive time on the demo node's clock
    volts_msgs = [(t * 1e-9, np.asarray(m.data, dtype=float))
                  for t, m in _deserialized(rec, '/valve_voltages') if len(m.data) == 3]
    vt = np.array([t for t, _ in volts_msgs])
    vv = np.array([v for _, v in volts_msgs]).reshape(-1, 3)
    in_window = (vt >= t_start) & (vt < t_start + duration_s)
    volts = vv[in_window]
    wall = float(wall_all[idx[-1]] - wall_all[idx[0]]) * duration_s / max(tau[-1] - tau[0], 1e-9)
    record = metrics_record(opts.controller, opts.scenario, opts.seed, duration_s, err, F1,
                            volts, wall)
    trace: dict[str, FloatArray] = {'t': tau, 'q': q, 'q_ref': q_ref, 'err': err, 'F1_C1': F1}
    # the command in force at each instant (the newest received), for the figures
    if vt.size:
        k = np.clip(np.searchsorted(vt, stamps[idx], side='right') - 1, 0, vt.size - 1)
        trace['u'] = vv[k]
    else:
        trace['u'] = np.zeros_like(q)
    nn = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, np.asarray(m.velocity),
           np.asarray(m.effort)) for _, m in _deserialized(rec, '/funnel_controller/nn_estimates')]
    nn = [x for x in nn if x[1].size == 3 and x[2].size == 3]
    if nn:
        nt = np.array([x[0] for x in nn])
        k = np.clip(np.searchsorted(nt, stamps[idx], side='right') - 1, 0, nt.size - 1)
        trace['nn2'] = np.array([x[1] for x in nn])[k]             # rad/s^2
        trace['nn3'] = np.array([x[2] for x in nn])[k] * 1e-3      # N/s on the wire -> kN/s
    return record, trace


def _table(record: dict[str, Any]) -> str:
    from exca_funnel_control.evaluation.metrics import table_markdown
    return table_markdown([record], JOINT_LABELS)


# ---------------------------------------------------------------------------- outputs
def write_bag(path: Path, rec: Recorder) -> Path:
    """Every recorded message as a rosbag2 folder (version 9, MCAP storage) at ``path``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    if path.exists():
        if not (path / 'metadata.yaml').is_file():
            raise DemoError(f'{path} exists and is no rosbag2 folder: not overwriting it')
        shutil.rmtree(path)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, ros_type_name(cls), typestore=store)
                       for topic, cls in rec.topics.items() if rec.counts[topic] > 0}
        for topic, t_ns, data in sorted(rec.messages, key=lambda m: m[1]):
            writer.write(connections[topic], t_ns, data)
    return path


def write_outputs(out: Path, record: dict[str, Any], trace: dict[str, FloatArray], table: str,
                  opts: DemoOptions, rec: Recorder) -> list[Path]:
    from exca_funnel_control.evaluation.report import json_safe, write_figures

    files = []
    path = out / 'metrics.json'
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(json_safe(record), fh, indent=2, allow_nan=False)
        fh.write('\n')
    files.append(path)
    path = out / 'table.md'
    path.write_text(f'# {opts.controller} on {opts.scenario} over DDS (exca_eval demo)\n\n'
                    + table, encoding='utf-8')
    files.append(path)
    if opts.figures:
        steps = make_scenario(opts.scenario).torque_steps
        files += write_figures(out, {opts.controller: trace}, [record], opts.scenario,
                               step_onset_s=steps[0].t_start_s if steps else None)
    if opts.record:
        files.append(write_bag(out / BAG_NAME, rec))
    return files


# ---------------------------------------------------------------------------- command line
def add_arguments(p: Any) -> None:
    opt.add_controller(p)
    opt.add_scenario(p, required=False, note="the plant's scenario_file, event times shifted "
                     "to the trajectory's start")
    p.add_argument('--passes', type=int, default=2, metavar='N',
                   help='leveling passes of 10 s each (default 2)')
    opt.add_duration(p, None, 'seconds of leveling reference instead of --passes, for '
                     'short runs')
    p.add_argument('--realtime-factor', type=float, default=1.0, metavar='F',
                   help="speed of the plant's /clock against real time (default 1.0)")
    p.add_argument('--wall-clock', action='store_true',
                   help="both nodes on the system clock, as against a real bench (realtime "
                   "factor 1 only), instead of the default: the plant owns time, publishes "
                   "/clock and the controller runs with use_sim_time. On a loaded 2-core "
                   "machine the Python nodes' timers then jitter by 15-30 ms, which C1 does "
                   "not tolerate well")
    p.add_argument('--trigger', default='timer', choices=('timer', 'samples'),
                   help="funnel_controller's step trigger: each tick of its timer (default) "
                   "or the first joint and pressure samples after each tick "
                   "(docs/ros_interface.md)")
    opt.add_seed(p, "seed of the plant's sensor noise")
    opt.add_out_dir(p, required=False, default=str(DEFAULT_OUT),
                    holds=f'default {DEFAULT_OUT}; files of the same name are overwritten')
    p.add_argument('--no-record', action='store_true',
                   help='no rosbag2/MCAP recording (metrics and figures only)')
    p.add_argument('--no-figures', action='store_true', help='no PNG figures')
    p.add_argument('--start-delay', type=float, default=DemoOptions.start_delay_s, metavar='S',
                   help="wall seconds from the plant's start to the trajectory's start in a "
                   "scenario with timed events (step, sandbag; their times are shifted by "
                   f"it; default {DemoOptions.start_delay_s:g})")
    opt.add_commissioned(p, "a plant_sim of its own over DDS ('exca_eval deadband --ros'; the "
                         "same plant, empty bucket; about 45 s)", 'funnel_controller then '
                         'starts with measured_deadband_V set to the estimate')


def options_from_args(args: Any) -> DemoOptions:
    return DemoOptions(controller=args.controller, scenario=args.scenario, passes=args.passes,
                       duration_s=args.duration, realtime_factor=args.realtime_factor,
                       sim_time=False if args.wall_clock else True, seed=args.seed,
                       out=Path(args.out), record=not args.no_record,
                       figures=not args.no_figures, start_delay_s=args.start_delay,
                       controller_params={'trigger': args.trigger},
                       commissioned=args.commissioned)


def cmd_demo(args: Any) -> int:
    """``exca_eval demo``: exit 0 when the run was clean, 1 when it ran but was not."""
    from exca_funnel_control.evaluation.report import summary_line
    opts = options_from_args(args)
    try:
        result = run_demo(opts)
    except DemoError as exc:
        print(f'exca_eval demo: failed: {exc}', file=sys.stderr)
        return 1
    print()
    samples = result.record['demo']['samples']
    print(f'Tracking error over DDS (true angle - reference, deg; {samples} control instants):')
    print(result.table)
    print(summary_line(result.record))
    comm = result.record['demo'].get('commissioning')
    if comm:
        print(f"commissioned: the ramp test measured {comm['deadband_V']:.3f} V (plant "
              f"{comm['plant_deadband_V']} V; per valve "
              + ', '.join(f'{k} {v:.3f}' for k, v in comm['estimates_V'].items())
              + f") in {comm['wall_s']:.1f} s")
    for path in result.files:
        print(f'wrote {path}')
    t = result.timings_s
    print(f"demo: {t['total']:.1f} s wall (start-up {t.get('start_up', math.nan):.1f} s, "
          f"recording {t.get('recording', math.nan):.1f} s, stop {t.get('stop', math.nan):.1f} s"
          f", outputs {t.get('outputs', math.nan):.1f} s); exit codes {result.exit_codes}")
    problems = []
    if result.fault:
        problems.append(f'fault reported: {result.fault}')
    if any(c != 0 for c in result.exit_codes.values()):
        problems.append(f'a node did not exit with 0: {result.exit_codes}')
    if any(result.left_behind.values()):
        problems.append(f'shared-memory files left behind: {result.left_behind}')
    if comm and comm['shm_left_behind']:
        problems.append(f"shared-memory files left behind by the commissioning plant_sim: "
                        f"{comm['shm_left_behind']}")
    for p in problems:
        print(f'exca_eval demo: {p}', file=sys.stderr)
    return 0 if not problems else 1


def configure(p: Any) -> None:
    """``exca_eval demo`` (cli.COMMANDS)."""
    p.description = (
        "Start plant_sim and funnel_controller as two processes (loopback DDS, own ROS "
        "domain), send the leveling trajectory, record every topic, stop both with SIGINT "
        "and write into DIR: metrics.json (the metrics object of exca_eval run from "
        "/plant_sim/true_joint_states, plus a 'demo' section), table.md (the paper's Table 2 "
        "layout, also printed), the figures of exca_eval compare and run/ (a rosbag2 folder "
        "with run.mcap). Exit status 0 when both nodes exited with 0, left no shared memory "
        "and reported no fault; 1 otherwise; 2 on bad options.")
    p.epilog = opt.example('demo --controller C1 --scenario step --out demo_step')
    add_arguments(p)
    p.set_defaults(func=cmd_demo)
