# SPDX-License-Identifier: Apache-2.0
"""The in-process closed loop: a core controller against the core plant.

The controller runs at ``control_rate_hz`` (100) and its command is held (zero-order
hold) between steps; the plant integrates at its own substep (1 kHz) and the sensors
sample at their rate (200 Hz), so the controller sees the newest delivered sample, with
noise and any latency. Same code, same numbers as the two ROS nodes (parity: test_parity).

Evaluation scenarios (``exca_eval run --scenario``, :data:`SCENARIOS`) are the files
``config/scenarios/<name>.yaml`` (:func:`make_scenario`), the same files ``plant_sim``
reads: ``nominal`` (repeated leveling passes), ``step`` (plus the paper's Fig. 9 step
disturbance) and ``sandbag`` (plus the paper's two 30 kg sandbags). Every one runs a
plant that is *not* the controller's model (:data:`PLANT_DEVIATION`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
import time
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.control.factory import make_controller
from exca_funnel_control.evaluation.metrics import metrics_record
from exca_funnel_control.model.params import PlantDeviation
from exca_funnel_control.model.types import Controller, ControllerInput, Reference
from exca_funnel_control.reference.leveling import LevelingPass
from exca_plant_sim.bridge import bridge_sensor_settings, BridgeSettings, CommandHold  # noqa: F401
from exca_plant_sim.corners import load_plant, PlantSpec
from exca_plant_sim.effects import PlantEffects  # noqa: F401  (re-exported)
from exca_plant_sim.faults import FaultInjector, FaultSchedule
from exca_plant_sim.files import load_scenario
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.scenario import PayloadEvent, Scenario
from exca_plant_sim.sensors import Sensors, SensorSettings

FloatArray = NDArray[np.float64]

#: how the evaluation plant differs from the nominal model (stated in docs/results.md)
PLANT_DEVIATION = PlantDeviation(
    mass_scale=(1.10, 1.10, 1.15),      # +10 % boom and arm (hoses, pins), +15 % bucket (soil)
    inertia_scale=(1.10, 1.10, 1.15),
    friction_scale=1.3,                 # seals 30 % stickier than modelled
    beta_e_scale=0.85,                  # more entrained air than assumed
    valve_gain_scale=(0.92, 1.08, 0.95),  # valve-to-valve spread of a 4WREE batch
    leakage_scale=2.0,                  # twice the leakage
    spool_tau_scale=1.3,                # a slower spool than the nominal 10 ms
    deadband_V=0.15,                    # 1.5 % overlap instead of the compensated 1 %
)

#: the scenarios ``exca_eval`` offers, each a file ``config/scenarios/<name>.yaml``
SCENARIOS = ('nominal', 'step', 'sandbag', 'initial_error')

#: second word of the seed of an evaluation's fault injector (noise bursts, jitter)
FAULT_STREAM = 7


def scenario_file(name: str) -> str:
    """Return the file of scenario ``name`` under the package's ``config/``.

    For example ``scenarios/step.yaml``; ValueError unless ``name`` is one of :data:`SCENARIOS`.
    """
    if name not in SCENARIOS:
        raise ValueError(f'scenario = {name!r}: must be one of {SCENARIOS}')
    return f'scenarios/{name}.yaml'


def make_scenario(name: str) -> Scenario:
    """Scenario ``name`` of :data:`SCENARIOS`, read from its file (:func:`scenario_file`)."""
    return load_scenario(scenario_file(name))


@dataclass
class Trace:
    """Signals of a closed-loop run, one row per control step."""

    t: list[float] = field(default_factory=list)
    q: list[FloatArray] = field(default_factory=list)          # true, rad
    qd: list[FloatArray] = field(default_factory=list)         # true, rad/s
    q_ref: list[FloatArray] = field(default_factory=list)
    u: list[FloatArray] = field(default_factory=list)
    pressures: list[FloatArray] = field(default_factory=list)  # true, Pa
    signals: dict[str, list[FloatArray]] = field(default_factory=dict)
    breaches: int = 0
    first_breach: str | None = None

    def array(self, name: str) -> FloatArray:
        if name in ('t', 'q', 'qd', 'q_ref', 'u', 'pressures'):
            return np.asarray(getattr(self, name))
        return np.asarray(self.signals[name])


def resolve_plant(plant: "str | PlantSpec | None") -> "PlantSpec | None":
    """Return the :class:`~exca_plant_sim.corners.PlantSpec` of a corner plant (or the spec)."""
    if plant is None or isinstance(plant, PlantSpec):
        return plant
    return load_plant(str(plant))


def make_plant(spec: PlantSpec, scenario: Scenario | None = None) -> ExcavatorPlant:
    """Return the plant of ``spec`` running ``scenario``.

    With the spec's payload in the bucket from t = 0 (an event at t = 0 before the scenario's own;
    :func:`start_state` holds it).
    """
    scenario = scenario or Scenario()
    if spec.payload_kg > 0.0:
        scenario = dataclasses.replace(
            scenario, payloads=[PayloadEvent(spec.payload_kg, t_s=0.0), *scenario.payloads])
    return ExcavatorPlant(deviation=spec.deviation, effects=spec.effects, scenario=scenario)


def start_state(plant: ExcavatorPlant, q0: FloatArray) -> FloatArray:
    """Return the plant at rest at ``q0`` (rad), holding whatever its scenario loads at t = 0.

    Without a payload due at t = 0 this is ``plant.equilibrium(q0)``.
    """
    if any(ev.t_s is not None and ev.t_s <= 0.0 for ev in plant.scenario.payloads):
        plant.fire_due_events(0.0, np.asarray(q0, dtype=float))
    return plant.equilibrium(q0)


def prime_sensors(sensors: Sensors, x0: FloatArray) -> int:
    """Give the sensors the samples they took of the resting state ``x0`` before t = 0.

    With a latency L > 0 no sample taken from t = 0 on is delivered before t = L; the arm
    rests at ``x0`` before the run, so the samples at t = -k T (k = ceil(L / T), ..., 1;
    T the sample period) are those the bench would hold. They take their noise from the
    sensors' generator like any sample. Returns k (0 for L = 0: nothing is drawn).
    """
    period = sensors.period_s
    k = math.ceil(sensors.settings.latency_s / period - 1e-9)
    for j in range(k, 0, -1):
        sensors.sample(-j * period, x0)
    return k


def run_closed_loop(controller: Controller, plant: ExcavatorPlant, sensors: Sensors,
                    reference: Callable[[float], Reference], duration_s: float, x0: FloatArray,
                    control_rate_hz: float = 100.0,
                    record: tuple[str, ...] = ('e1', 'F1_C1', 'nn2', 'nn3', 'qd_est', 'F2', 'F3',
                                               'e2', 'e3', 'deadband_V', 'flow_gain_extend',
                                               'flow_gain_retract', 'load_tare_kN'),
                    faults: Any = None, bridge: BridgeSettings | None = None) -> Trace:
    """Run ``controller`` on ``plant`` for ``duration_s`` from state ``x0``.

    The sensors sample every ``1 / sensors.settings.rate_hz`` s (rounded so that a whole
    number of samples fits a control period); the controller steps on the first sample of
    its period. Without ``bridge`` its command acts at once and is held until its next
    step. With ``bridge`` (:class:`~exca_plant_sim.bridge.BridgeSettings`) the command
    goes through the bridge's zero-order hold (:class:`~exca_plant_sim.bridge.CommandHold`):
    it acts from the first bridge tick after it arrives, one bridge period late for any
    transport in (0, T_b]; the sensors must then sample at the bridge's rate
    (:func:`~exca_plant_sim.bridge.bridge_sensor_settings`).

    ``faults`` (optional): an :class:`exca_plant_sim.faults.FaultInjector`, or anything with
    its methods, applied as in ``plant_sim``: ``state(t, x, plant)`` to the plant state at
    every sensor period, ``measurement(t, m)`` to the sample the controller reads (None:
    nothing new has arrived, it reads the previous one again) and ``command(t, u, x)`` to
    the command the plant gets. The trace keeps the controller's own command.
    """
    dt_c = 1.0 / control_rate_hz
    ratio = sensors.period_s
    n_sub = max(1, int(round(dt_c / ratio)))
    dt_s = dt_c / n_sub
    hold = None
    if bridge is not None:
        if abs(sensors.settings.rate_hz - bridge.rate_hz) > 1e-9 * bridge.rate_hz:
            raise ValueError(f'sensors at {sensors.settings.rate_hz:g} Hz, bridge at '
                             f'{bridge.rate_hz:g} Hz: the bridge samples the sensors, give '
                             'them its rate (bridge_sensor_settings)')
        ticks = bridge.period_s / dt_s
        if abs(ticks - round(ticks)) > 1e-6 or round(ticks) < 1:
            raise ValueError(f'bridge period {bridge.period_s:g} s: must be a whole number '
                             f'of sensor periods ({dt_s:g} s)')
        hold = CommandHold(bridge)
    trace = Trace(signals={k: [] for k in record})
    x = np.array(x0, dtype=float)
    prime_sensors(sensors, x)
    controller.restart_funnel(0.0)
    n = int(round(duration_s / dt_c))
    u = np.zeros(3)
    seen = None                     # with faults: the sample the controller read last
    for k in range(n):
        t = k * dt_c
        for s in range(n_sub):
            ts = t + s * dt_s
            if faults is not None:
                x = faults.state(ts, x, plant)
            sensors.sample(ts, x)
            if s == 0:
                m = sensors.delivered(ts)
                if faults is not None:
                    arrived = faults.measurement(ts, m)
                    seen = arrived if arrived is not None else seen
                    m = seen if seen is not None else m
                ref = reference(t)
                out = controller.step(t, dt_c, ControllerInput(m.q, m.pressures, None, m.t), ref)
                u = out.u
                if hold is not None:
                    hold.issue(t, u)
                if out.breach is not None:
                    trace.breaches += 1
                    trace.first_breach = trace.first_breach or f't = {t:.2f} s: {out.breach}'
                trace.t.append(t)
                trace.q.append(x[0:3].copy())
                trace.qd.append(x[3:6].copy())
                trace.q_ref.append(ref.q)
                trace.u.append(u.copy())
                trace.pressures.append(x[6:12].copy())
                for key in record:
                    if key in out.signals:
                        trace.signals[key].append(np.asarray(out.signals[key]).copy())
            u_valves = u if hold is None else hold.held(ts)
            x = plant.step(ts, x, u_valves if faults is None else faults.command(ts, u_valves, x),
                           dt_s)
    return trace


def evaluate(controller_name: str, scenario_name: str, seed: int = 0, duration_s: float = 20.0,
             noise: bool = True, gains_overrides: dict[str, Any] | None = None,
             deviation: PlantDeviation | None = None,
             deadband_V: float | None = None, sensor_latency_s: float = 0.0,
             faults: FaultSchedule | None = None,
             plant: "str | PlantSpec | None" = None) -> tuple[dict[str, Any], Trace]:
    """One evaluation run: returns the metrics object and the trace.

    ``plant``: a named corner plant (``config/plants/corners.yaml``) or a
    :class:`~exca_plant_sim.corners.PlantSpec`: its deviation, effects, sensors (noise
    off with ``noise=False``, ``sensor_latency_s`` added to its own), bridge and payload
    replace the evaluation plant's (:data:`PLANT_DEVIATION`); not with ``deviation``.

    ``deadband_V``: a measured deadband (V) the controller is commissioned with
    (:func:`~exca_funnel_control.control.factory.make_controller`); None: not commissioned.
    ``sensor_latency_s``: every sample reaches the controller this much later (s), with
    its sample time as its stamp. ``faults``: injected as by ``plant_sim``
    (:class:`~exca_plant_sim.faults.FaultInjector`, random numbers from ``seed``). The
    node's fail-safe rules are not in this loop: the bare controller gets what the
    faults leave of the samples (a NaN sample makes it raise).
    Given, both are in the metrics object (``sensor_latency_s``, ``faults``).
    """
    ref = LevelingPass()
    spec = resolve_plant(plant)
    bridge = None
    if spec is None:
        sim = ExcavatorPlant(deviation=deviation if deviation is not None else PLANT_DEVIATION,
                             scenario=make_scenario(scenario_name))
        sensor_settings = SensorSettings(noise=noise, latency_s=sensor_latency_s)
    else:
        if deviation is not None:
            raise ValueError('evaluate: give plant or deviation, not both')
        sim = make_plant(spec, make_scenario(scenario_name))
        sensor_settings = dataclasses.replace(
            spec.sensors, noise=noise and spec.sensors.noise,
            latency_s=spec.sensors.latency_s + sensor_latency_s)
        bridge = spec.bridge
    sensors = Sensors(sim.kin, sensor_settings, np.random.default_rng(seed))
    controller = make_controller(controller_name, gains_overrides=gains_overrides,
                                 deadband_V=deadband_V)
    x0 = start_state(sim, ref.q_start + np.asarray(sim.scenario.initial_offset_rad))
    injector = None
    if faults is not None and faults.faults:
        # a stream of its own, so the sensor noise is the same with and without faults
        injector = FaultInjector(faults, np.random.default_rng([seed, FAULT_STREAM]),
                                 x_initial=x0)
    t0 = time.perf_counter()
    trace = run_closed_loop(controller, sim, sensors, ref.sample, duration_s, x0,
                            faults=injector, bridge=bridge)
    wall = time.perf_counter() - t0
    err = trace.array('q') - trace.array('q_ref')
    record = metrics_record(controller_name, scenario_name, seed, duration_s, err,
                            trace.array('F1_C1'), trace.array('u'), wall)
    if spec is not None:
        record['plant'] = spec.summary()
    if sensor_latency_s:
        record['sensor_latency_s'] = sensor_latency_s
    if injector is not None:
        record['faults'] = [f'{f.describe()} from {f.start_s:g} s'
                            + ('' if math.isinf(f.duration_s) else f' for {f.duration_s:g} s')
                            for f in faults.faults]
    return record, trace
