# SPDX-License-Identifier: Apache-2.0
r"""``exca_eval bench`` and ``exca_eval soak``: how fast the loop runs and how long it lasts.

``bench`` measures, on this machine (docs/benchmarks.md gives the numbers and the
command that produced them):

* **controller step time** (µs; p50, p99, max) of C1, C2, C3 and PID: wall time of
  ``controller.step`` (``time.perf_counter_ns``) on a *recorded* input sequence: the
  measurements and references C1 saw in a closed-loop run on the evaluation plant
  (``closed_loop.evaluate``'s set-up, scenario ``nominal``). Every controller is fed the
  same sequence (open loop); the first 5 steps are not counted (first-call caches).
  The headline ``controller_step_us`` paces the steps as the node runs them, one per
  10 ms period (asleep in between, ``dt`` the measured interval); by then the caches
  the step uses have gone cold on this VM and it takes 3-4x as long as back to back,
  which ``controller_step_us_back_to_back`` reports (the machine's best case). The DDS
  run reports the node's own figure too (``node_step_compute_us``, its
  ``~/step_compute_time``).
* **DDS latency** (ms; p50, p99) of a ``funnel_controller`` subprocess fed by this
  process at 199.8 Hz (0.1 % off the plant's 200 Hz, so the phase of the samples against
  the control tick sweeps through every value every 5 s, as it would between two
  unsynchronised machines): for each control tick *k*, the latency is

  .. math:: L_k = t^{src}_{valve,k} - t^{stamp}_{j(k)}

  with :math:`t^{src}_{valve,k}` the DDS source timestamp of the /valve_voltages sample
  the tick published and :math:`t^{stamp}_{j(k)}` the ``header.stamp`` (system time,
  set right before ``publish``) of the /joint_states sample *j(k)* that tick used. So
  L is what the valve sees: DDS transport to the controller, the wait for the next tick
  (the loop runs on its own 100 Hz timer, not on the sensor), the step, and the
  publication. Which sample a tick used is read from outside, without a hook in the
  node: every sample carries its number *j* in ``velocity`` (bucket, j·1e-9 rad/s;
  a JointState velocity replaces the controller's speed estimate, so it comes back
  unchanged as the ``velocity`` of the tick's ``~/estimated_state``), and the tick's
  /valve_voltages sample is the latest one published (source timestamp) before that
  ``~/estimated_state``, at most 10 ms earlier and not paired with another tick (same
  tick: the node publishes the command first; a tick whose command was not received is
  counted in ``ticks_unpaired``). The parts are reported too:
  ``sample_age_at_tick_ms`` (tick time, the plot topics' stamp, minus the sample's
  stamp), ``tick_to_publish_ms`` (tick time to the command's source timestamp) and
  ``transport_ms`` (the command's source to receive timestamp, controller -> here).
  Measured twice, with the node's ``trigger`` parameter at ``timer`` (its default; the
  headline ``dds_latency_ms``) and at ``samples`` (``dds_trigger_samples``):
  there the step runs once the first joint and pressure samples after each tick are in
  (the bench publishes the pressures right after the joints), the "tick time" is the
  step's time (the pair's arrival), and the wait for the tick drops out.
* **control period jitter** (ms; p50, p99): :math:`|\Delta t^{src}_{valve} - 10\,ms|`
  over consecutive /valve_voltages publications while the controller runs.
* **plant realtime factor**: simulated s per wall s of ``ExcavatorPlant.step`` and
  ``Sensors.sample`` alone, stepped as the closed loop does (5 ms, sensors at 200 Hz)
  under the recorded run's commands (so the plant goes through the same states).
* **closed-loop realtime factor**: ``closed_loop.evaluate("C1", "nominal", 20 s)``,
  simulated s per wall s (controller + plant + sensors, in-process).
* ``period_fraction``: every figure over the 10 ms control period (p99 step time /
  10 ms, p99 latency / 10 ms, p99 jitter / 10 ms, and 1 / realtime factor = wall time
  to simulate one period / 10 ms); below 1 fits in a period.
* ``machine``: CPU model, cores, Python, numpy, pinocchio, load average at start/end.
* ``controller_kernels``: the seconds the controllers' numba kernels took to compile (an
  empty cache) or load (a warm one) before the first step
  (:func:`~exca_funnel_control.control.kernels.warm_up`), and whether they are compiled:
  with ``NUMBA_DISABLE_JIT=1`` the same bench times the plain-Python reference.

The machine may be shared and the VM stalls now and then (~100 ms): the headline is
p99, max is reported but means little. A benchmark is not a test: nothing here asserts.

``soak`` runs the in-process closed loop (core controller, core plant, sensors, faster
than real time) for ``--hours`` of simulated time of repeated leveling passes (10 s each:
out and back), with the payload changing every ``--payload-every`` passes through
0, 30, 60, 30 kg (sandbags picked up and dumped, applied as scenario payload events).
Once per pass it records the largest tracking error per joint (true angle minus
reference), the funnel breaches, the largest command, the NN weight norms and offsets,
the observer's states, the process's RSS memory (psutil) and the number of live Python
objects, then writes a JSON summary (and the per-pass records) and a PNG figure.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import gc
import json
import math
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.factory import CONTROLLERS, make_controller
from exca_funnel_control.control.kernels import KERNELS, warm_up
from exca_funnel_control.evaluation import options as opt
from exca_funnel_control.model.types import Controller, ControllerInput, ControlOutput, Reference

FloatArray = NDArray[np.float64]

CONTROL_PERIOD_S = 0.01            # the default rate_hz 100
SENSOR_RATE_HZ = 200.0             # plant_sim's default sensors.rate_hz
#: rate (Hz) of the bench's /joint_states publisher: 0.1 % slower than the plant's 200 Hz,
#: so the sample phase against the 100 Hz control tick sweeps through every value (once
#: in 5 s) instead of sitting at one arbitrary offset
BENCH_SAMPLE_RATE_HZ = 199.8
WARMUP_STEPS = 5                   # first steps not counted (first-call caches)
#: the bench publisher encodes sample j as velocity j * this (rad/s) on the bucket joint
ID_SCALE = 1e-9
#: payload cycle of the soak (kg), one entry every --payload-every passes
SOAK_PAYLOADS_KG = (0.0, 30.0, 60.0, 30.0)


# --------------------------------------------------------------------------- helpers
def percentiles(values: Sequence[float] | FloatArray) -> dict[str, float]:
    """p50, p99 and max of ``values`` (same unit), and how many there were."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'n': 0}
    return {'p50': float(np.percentile(a, 50)), 'p99': float(np.percentile(a, 99)),
            'max': float(a.max()), 'n': int(a.size)}


def _version(module: str) -> str | None:
    try:
        mod = __import__(module)
    except Exception:  # noqa: BLE001 - a missing library is reported as null
        return None
    return str(getattr(mod, '__version__', None))


def _distribution_version(name: str) -> str | None:
    from importlib import metadata
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as fh:
            for line in fh:
                if line.lower().startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=here, text=True,
                              capture_output=True, timeout=10)
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=here, text=True, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ('-dirty' if dirty.stdout.strip() else '')


def machine_info() -> dict[str, Any]:
    """Return what the figures were measured on."""
    import psutil
    return {
        'cpu_model': _cpu_model(),
        'cores_logical': os.cpu_count(),
        'cores_physical': psutil.cpu_count(logical=False),
        'cores_usable': len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity')
        else os.cpu_count(),
        'memory_total_GB': round(psutil.virtual_memory().total / 1e9, 2),
        'os': platform.platform(),
        'python': platform.python_version(),
        'numpy': _version('numpy'),
        'pinocchio': _version('pinocchio'),
        'rclpy': _distribution_version('ros-jazzy-rclpy'),
        'load_average': [round(v, 2) for v in os.getloadavg()],
        'git_commit': _git_commit(),
    }


def _write_json(path: Path, data: Any) -> None:
    from exca_funnel_control.evaluation.report import json_safe
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as fh:
        json.dump(json_safe(data), fh, indent=2, allow_nan=False)
        fh.write('\n')
    tmp.replace(path)


# --------------------------------------------------------------------------- recording
@dataclass(frozen=True)
class StepInput:
    """One recorded controller call."""

    t: float
    dt: float
    measurement: ControllerInput
    reference: Reference


class _Recorder:
    """Wraps a controller: records every call's inputs and command, changes nothing."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.name = inner.name
        self.inputs: list[StepInput] = []
        self.commands: list[FloatArray] = []

    def step(self, t: float, dt: float, measurement: ControllerInput,
             reference: Reference) -> ControlOutput:
        self.inputs.append(StepInput(t, dt, measurement, reference))
        out = self.inner.step(t, dt, measurement, reference)
        self.commands.append(np.array(out.u, dtype=float))
        return out

    def reset(self) -> None:
        self.inner.reset()

    def restart_funnel(self, t: float) -> None:
        self.inner.restart_funnel(t)


@dataclass
class Recording:
    """A closed-loop run's controller inputs and commands, and how to replay its plant."""

    inputs: list[StepInput]
    commands: list[FloatArray]
    duration_s: float
    seed: int
    scenario: str


def _evaluation_setup(scenario: str, seed: int) -> tuple[Any, Any, Any, FloatArray]:
    """Return the plant, sensors, reference and x0 of ``closed_loop.evaluate``."""
    from exca_funnel_control.evaluation.closed_loop import make_scenario, PLANT_DEVIATION
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.sensors import Sensors, SensorSettings
    ref = LevelingPass()
    plant = ExcavatorPlant(deviation=PLANT_DEVIATION, scenario=make_scenario(scenario))
    sensors = Sensors(plant.kin, SensorSettings(noise=True), np.random.default_rng(seed))
    return plant, sensors, ref, plant.equilibrium(ref.q_start)


def record_closed_loop(duration_s: float, seed: int = 0, scenario: str = 'nominal',
                       controller: str = 'C1') -> Recording:
    """Run ``controller`` in the evaluation closed loop and record what it was given."""
    from exca_funnel_control.evaluation.closed_loop import run_closed_loop
    plant, sensors, ref, x0 = _evaluation_setup(scenario, seed)
    rec = _Recorder(make_controller(controller))
    run_closed_loop(rec, plant, sensors, ref.sample, duration_s, x0)
    return Recording(rec.inputs, rec.commands, duration_s, seed, scenario)


def time_controller(kind: str, recording: Recording, paced: bool = True) -> dict[str, float]:
    """Step-time percentiles (µs) of a fresh ``kind`` controller on the recorded inputs.

    ``paced`` (the headline): as the node runs it, one step per control period and idle
    in between, with ``dt`` the measured interval between steps (the node's own rule).
    Otherwise back to back with the recorded ``dt``: the same code with the processor's
    caches hot, 3-4x faster on this VM (docs/benchmarks.md).
    """
    controller = make_controller(kind)
    controller.restart_funnel(recording.inputs[0].t)
    times_ns = []
    clock = time.perf_counter_ns
    period_ns = int(round(CONTROL_PERIOD_S * 1e9))
    next_ns = clock()
    t_prev: int | None = None
    for s in recording.inputs:
        dt = s.dt
        if paced:
            next_ns += period_ns
            wait_ns = next_ns - clock()
            if wait_ns > 0:
                time.sleep(wait_ns * 1e-9)
            else:
                next_ns = clock()               # late: no burst to catch up
        t0 = clock()
        if paced and t_prev is not None:
            dt = (t0 - t_prev) * 1e-9
        controller.step(s.t, dt, s.measurement, s.reference)
        t_prev = t1 = clock()
        times_ns.append(t1 - t0)
    return percentiles(np.asarray(times_ns[WARMUP_STEPS:], dtype=float) * 1e-3)


def plant_realtime_factor(recording: Recording) -> dict[str, float]:
    """Plant + sensors alone under the recorded commands (zero-order hold per period)."""
    plant, sensors, _, x = _evaluation_setup(recording.scenario, recording.seed)
    n_sub = int(round(CONTROL_PERIOD_S * SENSOR_RATE_HZ))
    dt_s = CONTROL_PERIOD_S / n_sub
    t0 = time.perf_counter()
    for k, u in enumerate(recording.commands):
        t = k * CONTROL_PERIOD_S
        for s in range(n_sub):
            ts = t + s * dt_s
            sensors.sample(ts, x)
            x = plant.step(ts, x, u, dt_s)
    wall = time.perf_counter() - t0
    sim = len(recording.commands) * CONTROL_PERIOD_S
    return {'realtime_factor': sim / wall, 'simulated_s': sim, 'wall_s': wall}


def closed_loop_realtime_factor(duration_s: float, controller: str = 'C1') -> dict[str, Any]:
    from exca_funnel_control.evaluation.closed_loop import evaluate
    record, trace = evaluate(controller, 'nominal', seed=0, duration_s=duration_s)
    return {'realtime_factor': float(record['realtime_factor']), 'simulated_s': duration_s,
            'wall_s': float(record['wall_s']), 'controller': controller,
            'funnel_breaches': int(record['funnel_breaches'])}


# --------------------------------------------------------------------------- DDS
def _pick_domain_id() -> int:
    """1..101, not this shell's ROS_DOMAIN_ID (whatever else runs there is left alone)."""
    taken = os.environ.get('ROS_DOMAIN_ID', '')
    d = os.getpid() % 101 + 1
    if taken.isdigit() and int(taken) == d:
        d = d % 101 + 1
    return d


def dds_latency(duration_s: float, controller: str = 'C1', domain_id: int | None = None,
                startup_timeout_s: float = 60.0, trigger: str = 'timer',
                node_command: Sequence[str] | None = None) -> dict[str, Any]:
    """Measure the sensor-to-command latency and period jitter of a funnel_controller subprocess.

    It runs with the given ``trigger`` parameter (timer or samples). ``node_command`` is
    the subprocess's command before its ``--ros-args`` (default: the executable's
    ``main``, ``python -m exca_funnel_control.ros.controller_node``);
    scripts/executor_latency.py passes one that spins the node on another executor.

    See the module docstring for the definitions. Raises RuntimeError if the controller
    does not start or leaves RUNNING during the measurement.
    """
    domain_id = _pick_domain_id() if domain_id is None else domain_id
    log_dir = Path(tempfile.mkdtemp(prefix='exca_bench_'))
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOG_DIR': str(log_dir / 'ros'),
           'PYTHONUNBUFFERED': '1'}
    # this process is a ROS process too: loopback discovery, and its logs out of ~/.ros
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', str(log_dir / 'ros'))
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    from exca_funnel_control.ros.common import (
        float_array_msg,
        joint_state_msg,
        PRESSURE_LABELS,
        time_to_seconds,
    )
    from exca_funnel_control.ros.reporter import status_source
    from exca_plant_sim.plant import ExcavatorPlant

    q0 = np.array([0.1656, -0.8577, -1.4024])           # rad, plant_sim's default q0
    p0 = ExcavatorPlant().equilibrium(q0)[6:12]         # Pa, the pressures holding it
    log_path = log_dir / 'funnel_controller.log'
    log = open(log_path, 'w', encoding='utf-8')
    # stale_timeout 0.5 s: a VM stall must not end the measurement with a fail-safe
    proc = subprocess.Popen(
        [*(node_command or (sys.executable, '-m', 'exca_funnel_control.ros.controller_node')),
         '--ros-args',
         '-p', f'controller:={controller}', '-p', 'stale_timeout:=0.5',
         '-p', f'trigger:={trigger}', '-p', 'autostart:=true'],
        env=env, stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('exca_bench', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    valves: list[tuple[int, int]] = []                  # (source ns, received ns)
    estimates: list[tuple[int, float, int]] = []        # (source ns, tick s, sample j)
    status: list[int] = []
    faults: list[str] = []                              # latched faults ("fault (0 V): ...")
    compute_s: list[float] = []                         # the node's ~/step_compute_time
    sent: dict[int, int] = {}                           # sample j -> stamp ns

    def on_valves(msg: Float64MultiArray, info: Any) -> None:
        valves.append((int(info['source_timestamp']), int(info['received_timestamp'])))

    def on_estimate(msg: JointState, info: Any) -> None:
        if len(msg.velocity) == 3:
            estimates.append((int(info['source_timestamp']), time_to_seconds(msg.header.stamp),
                              int(round(msg.velocity[2] / ID_SCALE))))

    def on_compute(msg: Float64) -> None:
        compute_s.append(msg.data)

    def on_status(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if status_source(s.name) == ('funnel_controller', 'control'):
                status.append(s.level[0])
                if s.message.startswith('fault'):
                    faults.append(s.message)

    node.create_subscription(Float64MultiArray, '/valve_voltages', on_valves, qos)
    node.create_subscription(JointState, '/funnel_controller/estimated_state', on_estimate, qos)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_status, qos)
    node.create_subscription(Float64, '/funnel_controller/step_compute_time', on_compute, qos)
    pub_joints = node.create_publisher(JointState, '/joint_states', 10)
    pub_pressures = node.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)
    pressures = float_array_msg(p0, PRESSURE_LABELS)
    period_ns = int(round(1e9 / BENCH_SAMPLE_RATE_HZ))

    def feed_until(done: Callable[[], bool], timeout_s: float, what: str) -> None:
        next_ns = time.monotonic_ns()
        deadline = time.monotonic() + timeout_s
        j = len(sent) + 1
        while not done():
            if proc.poll() is not None:
                raise RuntimeError(f'funnel_controller exited with {proc.returncode} '
                                   f'({what}); log: {log_path}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out: {what}; log: {log_path}')
            now = time.monotonic_ns()
            if now >= next_ns:
                msg = joint_state_msg(0.0, q0, [0.0, 0.0, j * ID_SCALE])
                stamp = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                pub_joints.publish(msg)
                pub_pressures.publish(pressures)
                sent[j] = stamp
                j += 1
                next_ns += period_ns
                if now - next_ns > 10 * period_ns:   # we stalled: do not burst to catch up
                    next_ns = now + period_ns
            executor.spin_once(timeout_sec=max(0.0, (next_ns - time.monotonic_ns()) * 1e-9))

    t_wall = time.monotonic()
    try:
        feed_until(lambda: bool(status) and status[-1] == 0 and len(estimates) > 50,
                   startup_timeout_s, 'controller running (OK on /diagnostics)')
        startup_s = time.monotonic() - t_wall
        first_v, first_e = len(valves), len(estimates)
        first_c = len(compute_s)
        t_end = time.monotonic() + duration_s
        feed_until(lambda: time.monotonic() >= t_end, duration_s + 30.0, 'measuring')
        executor.spin_once(timeout_sec=0.05)
        # a latched fault ends the measurement; the loop watchdog's unlatched ERROR (no
        # tick for two periods: a scheduling gap on a loaded machine) shows in the
        # period jitter figures instead
        if faults:
            raise RuntimeError(f'funnel_controller faulted during the measurement: '
                               f'{faults[0]}; log: {log_path}')
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        from exca_funnel_control.evaluation.demo import stop_process
        code = stop_process(proc, env)
        log.close()

    v_src = np.array([s for s, _ in valves[first_v:]], dtype=np.int64)
    v_rx = np.array([r for _, r in valves[first_v:]], dtype=np.int64)
    latency, age, tick_to_pub, unpaired = [], [], [], 0
    used = set()
    for src_e, tick_s, j in estimates[first_e:]:
        i = int(np.searchsorted(v_src, src_e, side='right')) - 1
        if i < 0 or i in used or src_e - v_src[i] > 10_000_000 or j not in sent:
            unpaired += 1
            continue
        used.add(i)
        latency.append((v_src[i] - sent[j]) * 1e-6)
        age.append((tick_s * 1e9 - sent[j]) * 1e-6)
        tick_to_pub.append((v_src[i] - tick_s * 1e9) * 1e-6)
    intervals_ms = np.diff(v_src) * 1e-6
    jitter = np.abs(intervals_ms - CONTROL_PERIOD_S * 1e3)
    lat = percentiles(latency)
    jit = percentiles(jitter)
    return {
        'dds_latency_ms': lat, 'period_jitter_ms': jit,
        'sample_age_at_tick_ms': percentiles(age),
        'tick_to_publish_ms': percentiles(tick_to_pub),
        'transport_ms': percentiles((v_rx - v_src) * 1e-6),
        'node_step_compute_us': percentiles(np.asarray(compute_s[first_c:]) * 1e6),
        'period_ms': percentiles(intervals_ms),
        'ticks_paired': len(latency), 'ticks_unpaired': unpaired,
        'samples_sent_per_s': BENCH_SAMPLE_RATE_HZ, 'controller': controller, 'trigger': trigger,
        'measured_s': duration_s, 'startup_s': round(startup_s, 2), 'domain_id': domain_id,
        'controller_exit_code': code, 'log_dir': str(log_dir),
    }


# --------------------------------------------------------------------------- bench
def run_bench(quick: bool = False, dds: bool = True, domain_id: int | None = None,
              dds_controller: str = 'C1', progress: Callable[[str], None] = print
              ) -> dict[str, Any]:
    """All bench figures as one JSON-able dict (see the module docstring)."""
    record_s = 2.0 if quick else 20.0
    loop_s = 2.0 if quick else 20.0
    dds_s = 2.0 if quick else 30.0
    result: dict[str, Any] = {'quick': quick, 'machine': machine_info(),
                              'control_period_ms': CONTROL_PERIOD_S * 1e3}
    result['controller_kernels'] = {'warm_up_s': warm_up(),
                                    'compiled': hasattr(KERNELS['joints12'], 'py_func'),
                                    'numba_cache_dir': os.environ.get('NUMBA_CACHE_DIR')}
    progress(f'bench: recording {record_s:g} s of C1 in the closed loop')
    recording = record_closed_loop(record_s)
    steps: dict[str, Any] = {}
    hot: dict[str, Any] = {}
    for kind in CONTROLLERS:
        steps[kind] = time_controller(kind, recording, paced=True)
        hot[kind] = time_controller(kind, recording, paced=False)
        progress(f"bench: {kind} step p50 {steps[kind]['p50']:.0f} us, p99 "
                 f"{steps[kind]['p99']:.0f} us, max {steps[kind]['max']:.0f} us (one per "
                 f"period); back to back p50 {hot[kind]['p50']:.0f} us, p99 "
                 f"{hot[kind]['p99']:.0f} us")
    result['controller_step_us'] = steps
    result['controller_step_us_back_to_back'] = hot
    result['controller_step_input'] = (f"{len(recording.inputs)} steps recorded from C1 on "
                                       f"the '{recording.scenario}' scenario, {record_s:g} s")
    plant = plant_realtime_factor(recording)
    result['plant_realtime_factor'] = plant['realtime_factor']
    result['plant'] = plant
    progress(f"bench: plant realtime factor {plant['realtime_factor']:.1f}")
    loop = closed_loop_realtime_factor(loop_s)
    result['closed_loop_realtime_factor'] = loop['realtime_factor']
    result['closed_loop'] = loop
    progress(f"bench: closed loop (C1, {loop_s:g} s) realtime factor "
             f"{loop['realtime_factor']:.1f}")
    period_ms = CONTROL_PERIOD_S * 1e3
    fraction: dict[str, Any] = {
        'controller_step_p99': {k: v['p99'] * 1e-3 / period_ms for k, v in steps.items()},
        'controller_step_p99_back_to_back': {k: v['p99'] * 1e-3 / period_ms
                                             for k, v in hot.items()},
        'plant_wall_per_period': 1.0 / plant['realtime_factor'],
        'closed_loop_wall_per_period': 1.0 / loop['realtime_factor'],
    }
    if dds:
        for trigger in ('timer', 'samples'):
            measure_s = dds_s if trigger == 'timer' else dds_s * 2.0 / 3.0
            progress(f'bench: DDS latency, {dds_controller} subprocess, trigger {trigger}, '
                     f'{measure_s:g} s')
            d = dds_latency(measure_s, dds_controller, domain_id, trigger=trigger)
            lat, jit = d.pop('dds_latency_ms'), d.pop('period_jitter_ms')
            if trigger == 'timer':          # the node's default: the headline figures
                result['dds_latency_ms'], result['period_jitter_ms'], result['dds'] = lat, jit, d
                suffix = ''
            else:
                result[f'dds_trigger_{trigger}'] = {'dds_latency_ms': lat,
                                                    'period_jitter_ms': jit, **d}
                suffix = f'_trigger_{trigger}'
            fraction[f'dds_latency_p99{suffix}'] = lat['p99'] / period_ms
            fraction[f'period_jitter_p99{suffix}'] = jit['p99'] / period_ms
            progress(f"bench: trigger {trigger}: DDS latency p50 {lat['p50']:.2f} ms, p99 "
                     f"{lat['p99']:.2f} ms; jitter p50 {jit['p50']:.3f} ms, p99 "
                     f"{jit['p99']:.3f} ms")
    result['period_fraction'] = fraction
    result['machine']['load_average_end'] = [round(v, 2) for v in os.getloadavg()]
    return result


# --------------------------------------------------------------------------- soak
def _rss_bytes() -> int:
    import psutil
    return int(psutil.Process().memory_info().rss)


def _learned_state(controller: Controller) -> dict[str, list[float]]:
    """Norms of the learned state a controller exposes (NN weights, observer)."""
    out: dict[str, list[float]] = {}
    for name in ('nn2', 'nn3'):
        nn = getattr(controller, name, None)
        if nn is not None:
            out[f'{name}_W_norm'] = np.sqrt((nn.W * nn.W).sum(axis=1)).tolist()
            out[f'{name}_eps'] = np.asarray(nn.eps, dtype=float).tolist()
    observer = getattr(controller, 'observer', None)
    if observer is not None:
        out['observer_d'] = np.asarray(observer.d, dtype=float).tolist()   # rad/s^2
        out['observer_v'] = np.asarray(observer.v, dtype=float).tolist()   # rad/s
    return out


def run_soak(hours: float, controller: str = 'C1', seed: int = 0, payload_every: int = 3,
             json_path: Path | None = None, png_path: Path | None = None,
             progress: Callable[[str], None] = print,
             commissioned: bool = False) -> dict[str, Any]:
    """Run the soak (see the module docstring); write JSON (every 10 % and at the end).

    ``commissioned``: the ramp test on the soak's plant first (same seed, empty bucket),
    and the controller commissioned with its estimate (``make_controller(deadband_V=)``).
    """
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.plant import ExcavatorPlant
    from exca_plant_sim.scenario import PayloadEvent, Scenario
    from exca_plant_sim.sensors import Sensors, SensorSettings

    if not (math.isfinite(hours) and hours > 0.0):
        raise ValueError(f'--hours = {hours!r}: must be a finite number > 0')
    if payload_every < 1:
        raise ValueError(f'--payload-every = {payload_every}: must be >= 1')
    from exca_funnel_control.evaluation.report import json_safe  # noqa: F401 - imported before the
    machine = machine_info()                              # loop, not counted as growth
    ref = LevelingPass()
    pass_s = 2.0 * (ref.dwell_s + ref.stroke_s)
    n_passes = max(1, int(math.ceil(hours * 3600.0 / pass_s)))
    plant = ExcavatorPlant(deviation=PLANT_DEVIATION, scenario=Scenario(name='soak'))
    sensors = Sensors(plant.kin, SensorSettings(noise=True), np.random.default_rng(seed))
    deadband = None
    if commissioned:
        from exca_funnel_control.evaluation.deadband_id import measured_deadband
        deadband = measured_deadband(PLANT_DEVIATION, seed)
        progress(f'soak: commissioned, the ramp test measured {deadband:.3f} V')
    ctrl = make_controller(controller, deadband_V=deadband)
    x = plant.equilibrium(ref.q_start)
    ctrl.restart_funnel(0.0)
    n_sub = int(round(CONTROL_PERIOD_S * SENSOR_RATE_HZ))
    dt_s = CONTROL_PERIOD_S / n_sub
    steps_per_pass = int(round(pass_s / CONTROL_PERIOD_S))
    u = np.zeros(3)
    records: list[dict[str, Any]] = []
    rss0 = _rss_bytes()
    t_wall0 = time.perf_counter()
    summary: dict[str, Any] = {}
    next_save = 0.1

    def finish(done: int) -> dict[str, Any]:
        s = _soak_summary(records, controller, seed, payload_every, pass_s, n_passes,
                          time.perf_counter() - t_wall0, rss0, machine)
        s['complete'] = done == n_passes
        s['commissioned_deadband_V'] = deadband
        if json_path is not None:
            _write_json(json_path, {**s, 'passes': records})
        return s

    k = 0
    for p in range(n_passes):
        mass = SOAK_PAYLOADS_KG[(p // payload_every) % len(SOAK_PAYLOADS_KG)]
        if p % payload_every == 0:
            # a payload event at the start of the pass (bucket at rest at x_start)
            plant.scenario = Scenario(payloads=[PayloadEvent(mass, t_s=k * CONTROL_PERIOD_S)],
                                      name='soak')
        err_max = np.zeros(3)
        err_sq = np.zeros(3)
        u_max = 0.0
        breaches = 0
        t_pass = time.perf_counter()
        for _ in range(steps_per_pass):
            t = k * CONTROL_PERIOD_S
            for s in range(n_sub):
                ts = t + s * dt_s
                sensors.sample(ts, x)
                if s == 0:
                    m = sensors.delivered(ts)
                    r = ref.sample(t)
                    out = ctrl.step(t, CONTROL_PERIOD_S,
                                    ControllerInput(m.q, m.pressures, None, m.t), r)
                    u = out.u
                    if out.breach is not None:
                        breaches += 1
                    e = np.abs(x[0:3] - r.q)
                    err_max = np.maximum(err_max, e)
                    err_sq += e * e
                    u_max = max(u_max, float(np.abs(u).max()))
                x = plant.step(ts, x, u, dt_s)
            k += 1
        applied = float(plant.rigid.payload_kg)
        if abs(applied - mass) > 1e-9:
            raise RuntimeError(f'soak: the plant carries {applied} kg, the schedule says '
                               f'{mass} kg: the payload event was not applied')
        wall = time.perf_counter() - t_pass
        records.append({
            'pass': p, 't_end_s': k * CONTROL_PERIOD_S, 'payload_kg': mass,
            'max_abs_error_deg': np.degrees(err_max).tolist(),
            'rms_error_deg': np.degrees(np.sqrt(err_sq / steps_per_pass)).tolist(),
            'funnel_breaches': breaches, 'max_abs_u_V': u_max,
            **_learned_state(ctrl),
            'state_finite': bool(np.all(np.isfinite(x))),
            'rss_MB': _rss_bytes() / 1e6, 'python_objects': len(gc.get_objects()),
            'wall_s': wall, 'realtime_factor': pass_s / wall,
        })
        if (p + 1) / n_passes >= next_save or p + 1 == n_passes:
            next_save += 0.1
            summary = finish(p + 1)
            progress(f"soak: pass {p + 1}/{n_passes} ({(p + 1) * pass_s / 3600:.3f} h "
                     f"simulated, {time.perf_counter() - t_wall0:.0f} s wall), max error "
                     f"{np.round(records[-1]['max_abs_error_deg'], 3).tolist()} deg, RSS "
                     f"{records[-1]['rss_MB']:.1f} MB")
    if png_path is not None:
        soak_figure(summary, records, png_path)
        summary['figure'] = str(png_path)
        if json_path is not None:
            _write_json(json_path, {**summary, 'passes': records})
    return summary


def _slope_per_hour(t_s: FloatArray, y: FloatArray) -> float:
    if len(t_s) < 2:
        return math.nan
    return float(np.polyfit(t_s / 3600.0, y, 1)[0])


def _soak_summary(records: list[dict[str, Any]], controller: str, seed: int,
                  payload_every: int, pass_s: float, n_passes: int, wall_s: float,
                  rss0: int, machine: dict[str, Any]) -> dict[str, Any]:
    t = np.array([r['t_end_s'] for r in records])
    err = np.array([r['max_abs_error_deg'] for r in records])          # (passes, 3)
    rss = np.array([r['rss_MB'] for r in records])
    objects = np.array([r['python_objects'] for r in records], dtype=float)
    tenth = max(1, len(records) // 10)
    half = len(records) // 2
    per_load: dict[str, Any] = {}
    for mass in sorted({r['payload_kg'] for r in records}):
        idx = [i for i, r in enumerate(records) if r['payload_kg'] == mass]
        per_load[f'{mass:g}'] = {
            'passes': len(idx),
            'first_pass_max_abs_error_deg': err[idx[0]].tolist(),
            'last_pass_max_abs_error_deg': err[idx[-1]].tolist(),
        }
    learned: dict[str, Any] = {}
    for key in ('nn2_W_norm', 'nn3_W_norm', 'nn2_eps', 'nn3_eps', 'observer_d'):
        if key in records[0]:
            a = np.array([r[key] for r in records])
            learned[key] = {'first': a[0].tolist(), 'last': a[-1].tolist(),
                            'max_abs': np.abs(a).max(axis=0).tolist()}
    return {
        'controller': controller, 'seed': seed, 'scenario': 'nominal plant deviation, '
        f'leveling passes of {pass_s:g} s, payload {list(SOAK_PAYLOADS_KG)} kg changing every '
        f'{payload_every} passes',
        'passes_planned': n_passes, 'passes_done': len(records),
        'simulated_h': float(t[-1] / 3600.0), 'wall_s': wall_s,
        'realtime_factor': float(t[-1] / wall_s),
        'funnel_breaches': int(sum(r['funnel_breaches'] for r in records)),
        'state_finite': all(r['state_finite'] for r in records),
        'max_abs_error_deg': {
            'first_tenth_mean': err[:tenth].mean(axis=0).tolist(),
            'last_tenth_mean': err[-tenth:].mean(axis=0).tolist(),
            'max': err.max(axis=0).tolist(),
            'slope_deg_per_h': [_slope_per_hour(t, err[:, j]) for j in range(3)],
            'by_payload_kg': per_load,
        },
        'learned_state': learned,
        # the second half's slope leaves out the first passes' warm-up (allocator pools,
        # caches); the per-pass records kept for the JSON grow it by ~11 objects a pass
        'rss_MB': {'before': rss0 / 1e6, 'first_pass': float(rss[0]), 'last_pass': float(rss[-1]),
                   'max': float(rss.max()), 'growth_after_first_pass': float(rss[-1] - rss[0]),
                   'slope_MB_per_h': _slope_per_hour(t, rss),
                   'slope_MB_per_h_second_half': _slope_per_hour(t[half:], rss[half:])},
        'python_objects': {'first_pass': records[0]['python_objects'],
                           'last_pass': records[-1]['python_objects'],
                           'slope_per_h_second_half': _slope_per_hour(t[half:], objects[half:])},
        'machine': machine,
    }


def soak_figure(summary: dict[str, Any], records: list[dict[str, Any]], path: Path) -> None:
    """Four panels against simulated time: errors and payload, NN norms, observer, RSS."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    h = np.array([r['t_end_s'] for r in records]) / 3600.0
    joints = ('boom', 'arm', 'bucket')
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex=True)
    ax = axes[0, 0]
    err = np.array([r['max_abs_error_deg'] for r in records])
    for j in range(3):
        ax.plot(h, err[:, j], '.-', ms=3, lw=0.8, label=joints[j])
    ax.set_ylabel('max |e1| per pass [deg]')
    ax.set_ylim(0.0, 1.35 * float(err.max()) if err.size and err.max() > 0 else 1.0)
    ax.legend(loc='upper left', ncol=3, fontsize=8)
    twin = ax.twinx()
    twin.step(h, [r['payload_kg'] for r in records], where='pre', color='grey', lw=0.8)
    twin.set_ylabel('payload [kg]', color='grey')
    ax.set_title('tracking error (true angle - reference)')
    ax = axes[0, 1]
    for key, style in (('nn2_W_norm', '-'), ('nn3_W_norm', '--')):
        if key in records[0]:
            a = np.array([r[key] for r in records])
            for j in range(3):
                ax.plot(h, a[:, j], style, lw=0.9, label=f'{key[:3]} {joints[j]}')
    ax.set_yscale('symlog', linthresh=1e-3)
    ax.set_ylabel('||W_hat|| (N2 rad/s^2, N3 kN/s)')
    ax.set_title('NN weight norms at the end of each pass')
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, ncol=2)
    ax = axes[1, 0]
    if 'observer_d' in records[0]:
        d = np.array([r['observer_d'] for r in records])
        for j in range(3):
            ax.plot(h, d[:, j], lw=0.9, label=joints[j])
        ax.legend()
    ax.set_ylabel('observer disturbance d [rad/s^2]')
    ax.set_xlabel('simulated time [h]')
    ax.set_title('observer state at the end of each pass')
    ax = axes[1, 1]
    ax.plot(h, [r['rss_MB'] for r in records], '.-', ms=3, lw=0.8)
    ax.set_ylabel('process RSS [MB]')
    ax.set_xlabel('simulated time [h]')
    ax.set_title(f"memory (growth after pass 1: "
                 f"{summary['rss_MB']['growth_after_first_pass']:+.1f} MB)")
    fig.suptitle(f"soak: {summary['controller']}, {summary['passes_done']} passes, "
                 f"{summary['simulated_h']:.2f} h simulated in {summary['wall_s']:.0f} s wall")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- CLI
def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _cmd_bench(args: argparse.Namespace) -> int:
    opt.check_controller(args.dds_controller, '--dds-controller')
    if args.domain_id is not None and not 1 <= args.domain_id <= 232:
        raise ValueError(f'--domain-id = {args.domain_id}: must be in [1, 232]')
    result = run_bench(args.quick, dds=not args.no_dds, domain_id=args.domain_id,
                       dds_controller=args.dds_controller, progress=_progress)
    result['command'] = 'exca_eval ' + ' '.join(sys.argv[1:]) if sys.argv else 'bench'
    _write_json(Path(args.json), result)
    print(f'wrote {args.json}')
    return 0


def _cmd_soak(args: argparse.Namespace) -> int:
    opt.check_controller(args.controller)
    json_path = Path(args.json)
    png = Path(args.png) if args.png else json_path.with_suffix('.png')
    summary = run_soak(args.hours, args.controller, args.seed, args.payload_every, json_path,
                       png, progress=_progress, commissioned=args.commissioned)
    print(f'wrote {json_path} and {png}')
    print(f"soak: {summary['passes_done']} passes, {summary['simulated_h']:.3f} h simulated, "
          f"realtime factor {summary['realtime_factor']:.1f}, breaches "
          f"{summary['funnel_breaches']}, RSS growth "
          f"{summary['rss_MB']['growth_after_first_pass']:+.1f} MB")
    return 0


def configure_bench(p: argparse.ArgumentParser) -> None:
    """``exca_eval bench`` (cli.COMMANDS)."""
    p.description = __doc__.split('``soak`` runs')[0]
    p.epilog = opt.example('bench --json bench.json',
                           'bench --quick --no-dds --json bench_quick.json')
    opt.add_json(p)
    p.add_argument('--quick', action='store_true',
                   help='short runs (2 s recording, 2 s closed loop, 2 s of DDS): for a '
                   'smoke test, not for figures')
    p.add_argument('--no-dds', action='store_true',
                   help='leave out the DDS measurement (no ROS subprocess)')
    opt.add_controller(p, option='--dds-controller',
                       what='controller of the funnel_controller subprocess')
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help="ROS_DOMAIN_ID of the DDS measurement (default: from the process "
                   "id, not this shell's ROS_DOMAIN_ID)")
    p.set_defaults(func=_cmd_bench)


def configure_soak(p: argparse.ArgumentParser) -> None:
    """``exca_eval soak`` (cli.COMMANDS)."""
    p.description = (
        "Run the in-process closed loop for --hours of simulated time (leveling passes of "
        "10 s, the payload cycling through "
        f"{', '.join(f'{m:g}' for m in SOAK_PAYLOADS_KG)} kg every --payload-every passes) "
        "and record once per pass: max and RMS tracking error per joint [deg], funnel "
        "breaches, max |u| [V], NN weight norms and offsets, observer states, RSS [MB], "
        "live Python objects, wall time. Writes the summary and the per-pass records as "
        "JSON (also every 10 % of the run) and a PNG figure. Not part of CI: an hour "
        "takes several minutes of wall time.")
    p.epilog = opt.example('soak --hours 1 --json soak/soak.json')
    p.add_argument('--hours', type=float, required=True, metavar='H',
                   help='simulated hours (at least one pass of 10 s is run)')
    opt.add_json(p)
    p.add_argument('--png', default=None, metavar='PATH',
                   help='output figure (default: the JSON path with .png)')
    opt.add_controller(p)
    opt.add_seed(p)
    p.add_argument('--payload-every', type=int, default=3, metavar='N',
                   help='passes between payload changes (default 3)')
    opt.add_commissioned(p, "the soak's plant",
                         'The JSON keeps the estimate as commissioned_deadband_V')
    p.set_defaults(func=_cmd_soak)
