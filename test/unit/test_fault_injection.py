# SPDX-License-Identifier: Apache-2.0
"""Fault injection in the core (exca_plant_sim.faults) and in the in-process closed loop.

Two layers, no ROS:

* what each fault does to a sample, a command, the plant state (hand values, the real
  plant where the physics matters: a stuck spool stays put through ``plant.step``);
* the in-process loop (``run_closed_loop(..., faults=...)``) against the real plant with
  sensor noise, supervised by the controller's own rules (``exca_funnel_control.safety.monitor``)
  the way ``funnel_controller`` uses them (:class:`Supervised`: the rules on what arrives,
  a latched fault, 0 V). The controller is a proportional double (the core controllers are
  being tuned; these tests are about detection and the fail-safe, not tracking): each
  fault must be detected by the rule docs/faults.md names, within its deadline, and the
  command must stay 0 V to the end (no automatic recovery).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from exca_funnel_control.evaluation.closed_loop import run_closed_loop
from exca_funnel_control.model.params import load_machine
from exca_funnel_control.model.types import ControlOutput, FunnelBreach, Reference
from exca_funnel_control.reference.leveling import LevelingPass
from exca_funnel_control.safety.monitor import (
    DIRECTION,
    ImplausibleInput,
    InputStream,
    JointStateCheck,
    MonitorSettings,
    PressureCheck,
    ValveWatchdog,
)
from exca_plant_sim.faults import Delivery, fault_from_dict, FaultInjector, FaultSchedule
from exca_plant_sim.plant import ExcavatorPlant
from exca_plant_sim.sensors import Measurement, Sensors, SensorSettings

REPO = Path(__file__).resolve().parents[2]
Q0 = np.round(LevelingPass().q_start, 4)                # rad, plant_sim's default q0
P0 = np.array([5.8e6, 2.0e6, 2.0e6, 9.8e6, 0.9e6, 2.0e6])   # Pa
STALE_S = 0.05                                          # s, stale_timeout
DT = 0.01                                               # s, control period


def sample(t: float, q: Any = Q0, p: Any = P0) -> Measurement:
    return Measurement(t=t, q=np.array(q, dtype=float), pressures=np.array(p, dtype=float),
                       strokes=np.zeros(3))


def injector(*faults: dict[str, Any], x_initial: Any = None, seed: int = 0) -> FaultInjector:
    return FaultInjector(FaultSchedule.from_dict({'faults': list(faults)}),
                         np.random.default_rng(seed), x_initial=x_initial)


def stream(inj: FaultInjector, times: Any, q: Any = Q0) -> list[tuple[float, Delivery]]:
    """(arrival time, delivery) of one new sample per time in ``times``."""
    out = []
    for t in times:
        t = round(float(t), 9)
        out += [(t, d) for d in inj.sensor(t, sample(t, q))]
    return out


# ------------------------------------------------------------------ schedule
@pytest.mark.parametrize('data, text', [
    ({'kind': 'smoke'}, "fault kind = 'smoke': must be one of freeze, dropout"),
    ({'kind': 'freeze', 'channel': 'clock'}, "freeze.channel = 'clock'"),
    ({'kind': 'freeze', 'valve': 'arm'}, "freeze: unknown key(s) ['valve']"),
    ({'kind': 'nan', 'target': 'stick'}, "nan.target = 'stick': must be one of boom, arm"),
    ({'kind': 'nan', 'channel': 'cylinder_pressures', 'target': 'arm'},
     "nan.target = 'arm': must be one of boom_cap"),
    ({'kind': 'noise', 'channel': 'all', 'sigma': 1.0}, 'sigma has one unit'),
    ({'kind': 'noise', 'sigma': -1.0}, 'noise.sigma = -1.0: must be finite and >= 0'),
    ({'kind': 'latency', 'start_s': -1.0}, 'latency.start_s = -1.0'),
    ({'kind': 'dropout', 'duration_s': 0.0}, 'dropout.duration_s = 0.0: must be > 0'),
    ({'kind': 'stuck_valve', 'valve': 'stick'}, "stuck_valve.valve = 'stick'"),
    ({'kind': 'pressure_offset', 'pressure': 6}, 'pressure_offset.pressure = 6'),
    ({'kind': 'payload', 'mass_kg': math.inf}, 'payload.mass_kg = inf'),
])
def test_a_bad_fault_is_refused_naming_the_key(data: dict, text: str) -> None:
    with pytest.raises(ValueError) as info:
        FaultSchedule.from_dict({'faults': [{'start_s': 1.0, **data}]})
    assert text in str(info.value) and str(info.value).startswith('faults[0]: ')


def test_names_become_indices_and_describe_shows_names() -> None:
    f = fault_from_dict({'kind': 'noise', 'channel': 'cylinder_pressures', 'target': 'arm_rod',
                         'sigma': 1e5, 'start_s': 2})
    assert (f.target, f.start_s, f.duration_s) == (3, 2.0, math.inf)
    assert f.describe() == 'noise(channel=cylinder_pressures, target=arm_rod, sigma=100000.0)'
    assert fault_from_dict({'kind': 'stuck_valve', 'valve': 'bucket_joint'}).valve == 2


def test_every_shipped_fault_file_loads_and_covers_every_kind() -> None:
    from exca_plant_sim.files import load_faults
    files = sorted((REPO / 'config' / 'faults').glob('*.yaml'))
    kinds = set()
    for path in files:
        schedule = load_faults(f'faults/{path.name}')
        assert schedule.name == path.stem and schedule.faults
        assert schedule == FaultSchedule.from_dict(yaml.safe_load(path.read_text()), path.stem)
        kinds |= {f.kind for f in schedule.faults}
    assert kinds == {'freeze', 'dropout', 'nan', 'noise', 'latency', 'stuck_valve',
                     'pressure_offset', 'clock_offset', 'payload', 'restart'}


# ------------------------------------------------------------------ sample and link faults
def test_clock_offset_shifts_only_the_joint_stamp_and_survives_freeze_and_latency() -> None:
    inj = injector({'kind': 'clock_offset', 'start_s': 1.0, 'duration_s': 0.1,
                    'offset_s': -0.03},
                   {'kind': 'latency', 'start_s': 1.0, 'duration_s': 0.2, 'latency_s': 0.01,
                    'channel': 'joint_states'})
    got = stream(inj, [0.99, 1.0, 1.05, 1.1, 1.12])
    by_sample = {round(d.t, 3): d for _, d in got if d.q is not None}
    assert by_sample[0.99].stamp == 0.99                          # before: the sample time
    assert by_sample[1.0].stamp == pytest.approx(0.97)            # during: 30 ms behind
    assert by_sample[1.05].stamp == pytest.approx(1.02)
    assert by_sample[1.1].stamp == 1.1                            # after: back on time
    assert all(d.clock_offset_s == 0.0 for _, d in got if d.q is None)   # pressures alone
    # the in-process hook hands the shifted stamp to the controller
    inj = injector({'kind': 'clock_offset', 'start_s': 0.0, 'offset_s': 0.02})
    m = Measurement(t=0.5, q=np.zeros(3), strokes=np.zeros(3), pressures=np.ones(6))
    assert inj.measurement(0.5, m).t == pytest.approx(0.52)
    # a freeze holds the stamp it froze, offset included
    inj = injector({'kind': 'clock_offset', 'start_s': 0.0, 'offset_s': 0.05},
                   {'kind': 'freeze', 'start_s': 1.0, 'duration_s': 0.02})
    frozen = [d.stamp for _, d in stream(inj, [1.0, 1.01]) if d.q is not None]
    assert frozen == pytest.approx([1.05, 1.05])
    with pytest.raises(ValueError, match='clock_offset.offset_s'):
        fault_from_dict({'kind': 'clock_offset', 'offset_s': math.nan})


def test_freeze_repeats_the_first_sample_values_and_stamp_then_lets_go() -> None:
    inj = injector({'kind': 'freeze', 'start_s': 1.0, 'duration_s': 0.03})
    times = [0.99, 1.0, 1.01, 1.02, 1.03, 1.04, 1.05]
    got = [inj.sensor(t, sample(t, q=Q0 + t))[0] for t in times]
    assert [d.t for d in got] == pytest.approx([0.99, 1.0, 1.0, 1.0, 1.03, 1.04, 1.05])
    for d in got[1:4]:                                             # values frozen too
        np.testing.assert_array_equal(d.q, Q0 + 1.0)
    np.testing.assert_array_equal(got[4].q, Q0 + 1.03)
    assert all(d.pressures is not None for d in got)
    frozen_p = injector({'kind': 'freeze', 'start_s': 0.0, 'channel': 'cylinder_pressures'})
    out = [frozen_p.sensor(t, sample(t, p=P0 + 1e3 * t))[0] for t in (0.0, 0.01, 0.02)]
    assert [d.t for d in out] == [0.0, 0.01, 0.02]                 # joints go on
    np.testing.assert_array_equal(out[2].pressures, P0)            # pressures frozen


def test_dropout_nan_noise_offset_change_only_their_target() -> None:
    inj = injector({'kind': 'dropout', 'start_s': 1.0, 'duration_s': 0.02,
                    'channel': 'joint_states'},
                   {'kind': 'nan', 'start_s': 2.0, 'duration_s': 0.01, 'target': 'arm'},
                   {'kind': 'noise', 'start_s': 3.0, 'duration_s': 0.01,
                    'channel': 'cylinder_pressures', 'target': 'bucket_rod', 'sigma': 1e5},
                   {'kind': 'pressure_offset', 'start_s': 4.0, 'pressure': 'boom_rod',
                    'offset_Pa': -3e6}, seed=3)
    d = inj.sensor(1.0, sample(1.0))[0]
    assert d.q is None and d.pressures is not None                 # joints dropped only
    d = inj.sensor(2.0, sample(2.0))[0]
    assert math.isnan(d.q[1]) and np.isfinite(d.q[[0, 2]]).all()
    d = inj.sensor(3.0, sample(3.0))[0]
    expected = P0[5] + np.random.default_rng(3).normal(0.0, 1e5)   # the generator handed in
    assert d.pressures[5] == pytest.approx(expected) and d.pressures[5] != P0[5]
    np.testing.assert_array_equal(d.pressures[:5], P0[:5])
    d = inj.sensor(4.0, sample(4.0))[0]
    assert d.pressures[1] == P0[1] - 3e6
    d = inj.sensor(5.0, sample(5.0))[0]
    np.testing.assert_array_equal(d.q, Q0)


def test_latency_delays_and_jitter_reorders_reproducibly() -> None:
    inj = injector({'kind': 'latency', 'start_s': 1.0, 'duration_s': 0.1, 'latency_s': 0.03})
    got = stream(inj, np.arange(0.98, 1.1, 0.01))
    arrivals = [(round(a, 3), round(d.t, 3)) for a, d in got]
    assert arrivals[:3] == [(0.98, 0.98), (0.99, 0.99), (1.03, 1.0)]   # a 30 ms gap
    assert all(round(a - s, 3) == 0.03 for a, s in arrivals[2:-1])
    # at 1.1 s the window closes: the new sample arrives at once, before the two in flight
    assert arrivals[-2:] == [(1.1, 1.07), (1.1, 1.1)]
    runs = []
    for _ in range(2):
        jit = injector({'kind': 'latency', 'start_s': 0.0, 'latency_s': 0.0, 'jitter_s': 0.05},
                       seed=11)
        runs.append([d.t for _, d in stream(jit, np.arange(0.0, 0.5, 0.005))])
    assert runs[0] == runs[1]                                     # seeded: reproducible
    assert any(b < a for a, b in zip(runs[0], runs[0][1:]))       # overtaking happens


def test_measurement_hook_holds_the_newest_of_each_stream() -> None:
    inj = injector({'kind': 'dropout', 'start_s': 0.02, 'duration_s': 0.02,
                    'channel': 'cylinder_pressures'})
    seen = [inj.measurement(t, sample(t, q=Q0 + t, p=P0 + t)) for t in (0.0, 0.01, 0.02, 0.03)]
    assert [m.t for m in seen] == [0.0, 0.01, 0.02, 0.03]
    np.testing.assert_array_equal(seen[3].pressures, P0 + 0.01)   # the last that arrived
    np.testing.assert_array_equal(seen[3].q, Q0 + 0.03)
    assert inj.measurement(0.04, sample(0.03)) is not None        # same sample: not new


# ------------------------------------------------------------------ valves and plant
@pytest.fixture(scope='module')
def plant() -> ExcavatorPlant:
    return ExcavatorPlant()


def test_a_stuck_spool_stays_put_through_the_plant_and_is_released(plant: ExcavatorPlant
                                                                   ) -> None:
    inj = injector({'kind': 'stuck_valve', 'start_s': 0.1, 'duration_s': 0.2, 'valve': 'arm'})
    x = plant.equilibrium(Q0)
    u = np.array([1.0, 3.0, -1.0])
    spools = []
    for k in range(80):
        t = round(k * 0.005, 9)
        u_plant = inj.command(t, -u if t >= 0.1 else u, x)
        x = plant.step(t, x, u_plant, 0.005)
        spools.append(x[12:15].copy())
    spools = np.array(spools)
    held = spools[20:59, 1]                                       # 0.1 s .. 0.295 s
    assert np.ptp(held) == 0.0 and held[0] > 2.0                  # stuck near +3 V
    assert spools[40, 0] < -0.9 and spools[40, 2] > 0.9           # the others follow -u
    assert spools[-1, 1] < 0.0                                    # released: follows -3 V


def test_payload_adds_to_the_scenario_and_restart_jumps_once(plant: ExcavatorPlant) -> None:
    x_initial = plant.equilibrium(Q0)
    inj = injector({'kind': 'payload', 'start_s': 1.0, 'duration_s': 1.0, 'mass_kg': 300.0},
                   {'kind': 'restart', 'start_s': 3.0}, x_initial=x_initial)
    x = plant.equilibrium(Q0 + 0.1)
    try:
        assert inj.state(0.5, x, plant) is x and plant.rigid.payload_kg == 0.0
        inj.state(1.0, x, plant)
        assert plant.rigid.payload_kg == 300.0 and inj.payload_kg(1.5) == 300.0
        inj.state(2.0, x, plant)
        assert plant.rigid.payload_kg == 0.0                      # released
        np.testing.assert_array_equal(inj.state(3.0, x, plant), x_initial)
        assert inj.state(3.1, x, plant) is x                      # once only
    finally:
        plant.rigid.set_payload(0.0)
    with pytest.raises(ValueError, match='needs x_initial'):
        injector({'kind': 'restart', 'start_s': 1.0})


# ------------------------------------------------------------------ the supervised loop
class PDouble:
    """u = -kp d (q - q_ref), d the joints' direction: a deterministic stand-in controller.

    Reports a funnel breach once |e1| >= bound.
    """

    name = 'p_double'

    def __init__(self, kp: float = 20.0, bound: float = math.inf) -> None:
        self.kp, self.bound = kp, bound

    def reset(self) -> None:
        pass

    def restart_funnel(self, t: float) -> None:
        pass

    def step(self, t: float, dt: float, m: Any, ref: Reference) -> ControlOutput:
        e1 = np.asarray(m.q, dtype=float) - ref.q
        breach = None
        if np.all(np.isfinite(e1)) and np.any(np.abs(e1) >= self.bound):
            j = int(np.argmax(np.abs(e1)))
            breach = FunnelBreach(1, j, float(e1[j]), self.bound)
        u = np.clip(-self.kp * np.asarray(DIRECTION) * np.nan_to_num(e1), -10.0, 10.0)
        return ControlOutput(u=u, signals={'e1': e1}, breach=breach)


class Supervised:
    """``funnel_controller``'s fail-safe in the in-process loop.

    The monitor's rules on every message that arrives (NaN, implausible, stale, frozen, late), the
    valve watchdog and funnel breaches on every step, the first fault latched, 0 V from then on. It
    wraps a :class:`FaultInjector` and has its ``state``/``measurement``/``command`` methods.
    """

    def __init__(self, inj: FaultInjector, controller: PDouble,
                 settings: MonitorSettings = MonitorSettings()) -> None:
        machine = load_machine()
        self.inj, self.controller, self.settings = inj, controller, settings
        self.joints = InputStream('/joint_states', changes='header.stamp has not changed')
        self.pressures = InputStream('/cylinder_pressures',
                                     changes='none of the 6 values has changed')
        self.jcheck = JointStateCheck(settings, machine.q_lower, machine.q_upper)
        self.pcheck = PressureCheck(settings)
        self.watchdog = ValveWatchdog(settings)
        self.fault: tuple[float, str] | None = None
        self.q: np.ndarray | None = None
        self.p: np.ndarray | None = None
        self.t_q = 0.0
        self.sent: list[tuple[float, np.ndarray]] = []     # (t, command to the valves)
        self._last_sample: float | None = None
        self._t_step: float | None = None
        self._u = np.zeros(3)

    def trip(self, t: float, reason: str) -> None:
        if self.fault is None:
            self.fault = (t, reason)

    def state(self, t: float, x: np.ndarray, plant: Any) -> np.ndarray:
        return self.inj.state(t, x, plant)

    def _joint_message(self, t: float, d: Delivery) -> None:
        if not np.all(np.isfinite(d.q)):
            self.joints.error = 'position is NaN'
            return self.trip(t, 'invalid /joint_states: position is NaN')
        try:
            fresh = self.jcheck.check(d.stamp, d.q)
        except ImplausibleInput as exc:
            self.joints.error = str(exc)
            return self.trip(t, f'invalid /joint_states: {exc}')
        self.joints.accept(t, fresh, d.stamp)
        if fresh:
            self.q, self.t_q = d.q, d.stamp

    def _pressure_message(self, t: float, d: Delivery) -> None:
        if not np.all(np.isfinite(d.pressures)):
            self.pressures.error = 'NaN'
            return self.trip(t, 'invalid /cylinder_pressures: NaN')
        try:
            changed = self.pcheck.check(d.pressures)
        except ImplausibleInput as exc:
            self.pressures.error = str(exc)
            return self.trip(t, f'invalid /cylinder_pressures: {exc}')
        self.pressures.accept(t, changed)
        self.p = d.pressures

    def measurement(self, t: float, m: Measurement) -> Measurement | None:
        new = None if m.t == self._last_sample else m
        self._last_sample, self._t_step = m.t, t
        for d in self.inj.sensor(t, new):
            if d.q is not None:
                self._joint_message(t, d)
            if d.pressures is not None:
                self._pressure_message(t, d)
        if self.q is None or self.p is None:
            return None
        problem = (self.joints.problem(t, STALE_S, STALE_S, self.settings.check_sample_age)
                   or self.pressures.problem(t, STALE_S, self.settings.pressure_freeze_timeout_s))
        if problem:
            self.trip(t, problem)
        return Measurement(t=self.t_q, q=self.q, pressures=self.p, strokes=m.strokes)

    def command(self, t: float, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        if t == self._t_step:                      # the controller's step at t: judge it
            self._t_step = None
            if self.fault is None and self.q is not None:
                e1 = self.q - self.reference(t).q
                if np.any(np.abs(e1) >= self.controller.bound):
                    self.trip(t, f'funnel breach: |e1| = {np.abs(e1).max():.4f} rad')
                reason = self.watchdog.update(t, self.q, np.asarray(u))
                if reason:
                    self.trip(t, reason)
            self._u = np.zeros(3) if self.fault else np.array(u, dtype=float)
            self.sent.append((t, self._u.copy()))
        return self.inj.command(t, self._u, x)

    def first_zero_after(self, t0: float) -> float:
        return next(t for t, u in self.sent if t >= t0 - 1e-9 and not u.any())

    def reference(self, t: float) -> Reference:           # set by run()
        raise NotImplementedError


def run(faults: list[dict[str, Any]], duration_s: float = 2.5, q_start: Any = Q0,
        reference: Any = None, bound: float = math.inf, seed: int = 1
        ) -> tuple[Supervised, Any]:
    plant = ExcavatorPlant()
    sensors = Sensors(plant.kin, SensorSettings(), np.random.default_rng(seed))
    inj = injector(*faults, x_initial=plant.equilibrium(Q0), seed=seed)
    controller = PDouble(bound=bound)
    sup = Supervised(inj, controller)
    ref = reference or (lambda t: Reference.hold(np.asarray(q_start, dtype=float)))
    sup.reference = ref                                     # type: ignore[method-assign]
    trace = run_closed_loop(controller, plant, sensors, ref, duration_s,
                            plant.equilibrium(np.asarray(q_start, dtype=float)),
                            record=('e1',), faults=sup)
    return sup, trace


def step_on_arm(t: float) -> Reference:
    """Hold Q0, then at 1.5 s a 0.2 rad step of the arm (the double answers with 4 V)."""
    return Reference.hold(Q0 + (np.array([0.0, 0.2, 0.0]) if t >= 1.5 else 0.0))


def test_no_fault_no_detection_with_sensor_noise() -> None:
    """The rules must not fire on a healthy plant: noise, holding, and a 4 V step move."""
    for reference in (None, step_on_arm):
        sup, trace = run([], duration_s=3.0, reference=reference, bound=0.3)
        assert sup.fault is None, sup.fault
        assert np.abs(trace.array('u')).max() > (3.0 if reference else 0.01)


#: fault (from 1.0 s), the rule's reason, when the rule fires (s; or the earliest and
#: latest time for a random or indirect detection), args of run()
LOOP_MATRIX = {
    'freeze': ({'kind': 'freeze', 'duration_s': 0.5}, '/joint_states is frozen',
               1.0 + STALE_S, {}),
    'dropout': ({'kind': 'dropout', 'duration_s': 0.5}, '/joint_states is stale',
                1.0 - DT + STALE_S, {}),
    'nan': ({'kind': 'nan', 'duration_s': 0.05, 'target': 'arm'},
            'invalid /joint_states: position is NaN', 1.0, {}),
    # random: the first sample pair whose difference beats the limit (p ~ 0.5 per sample)
    'noise': ({'kind': 'noise', 'duration_s': 0.3, 'target': 'boom', 'sigma': 0.1},
              'implausible jump: boom_joint', (1.0, 1.0 + 5 * DT), {}),
    'latency': ({'kind': 'latency', 'duration_s': 0.5, 'latency_s': 0.08, 'jitter_s': 0.02},
                '/joint_states is stale', 1.0 - DT + STALE_S, {}),
    'clock_offset': ({'kind': 'clock_offset', 'duration_s': 0.5, 'offset_s': 0.08},
                     "/joint_states is ahead of this node's clock", 1.0, {}),
    # -4 MPa on the boom rod's 2-3 MPa (what the hold leaves there): below the -0.7 MPa floor
    'pressure_offset': ({'kind': 'pressure_offset', 'pressure': 'boom_rod',
                         'offset_Pa': -4e6}, 'implausible pressure: boom_rod', 1.0, {}),
    'restart': ({'kind': 'restart'}, 'implausible jump: boom_joint', 1.0,
                {'q_start': Q0 + np.array([0.15, 0.2, 0.3])}),
    'stuck_valve': ({'kind': 'stuck_valve', 'valve': 'arm'},
                    'arm valve not responding (stuck valve?)', 1.5 + 0.25,
                    {'reference': step_on_arm}),
    # not seen by any rule: only as a tracking error (here the double's 0.03 rad "funnel")
    'payload': ({'kind': 'payload', 'mass_kg': 300.0}, 'funnel breach', (1.0, 1.5),
                {'bound': 0.03}),
}


@pytest.mark.parametrize('name', list(LOOP_MATRIX))
def test_loop_fault_is_detected_zero_volts_in_time_and_latched(name: str) -> None:
    fault, reason, t_rule, kwargs = LOOP_MATRIX[name]
    sup, trace = run([{'start_s': 1.0, **fault}], **kwargs)
    assert sup.fault is not None, f'{name}: not detected'
    t_fault, message = sup.fault
    assert reason in message, message
    if isinstance(t_rule, tuple):            # random or indirect: within the stated bounds
        assert t_rule[0] <= t_fault <= t_rule[1], (t_fault, t_rule)
        t_rule = t_fault
    assert t_rule - DT - 1e-9 <= t_fault <= t_rule + 2 * DT + 1e-9, (t_fault, t_rule)
    before = [u for t, u in sup.sent if t < 1.0]
    assert before and all(np.isfinite(u).all() for u in before)
    t_zero = sup.first_zero_after(t_fault)
    assert t_zero <= t_rule + 2 * DT + 1e-9                # 0 V within two periods
    # latched: 0 V to the end, long after the fault's own window closed
    assert all(not u.any() for t, u in sup.sent if t >= t_zero)
    assert sup.sent[-1][0] == pytest.approx(2.5 - DT)


def test_what_no_rule_sees_pressure_offset_in_range_and_a_light_payload() -> None:
    """Documented gaps (docs/faults.md).

    An in-range offset of +1 MPa and a 30 kg sandbag leave every rule silent; the double holds on
    (0.03 rad "funnel" not reached).
    """
    for fault in ({'kind': 'pressure_offset', 'pressure': 'boom_cap', 'offset_Pa': 1e6},
                  {'kind': 'payload', 'mass_kg': 30.0}):
        sup, trace = run([{'start_s': 1.0, **fault}], bound=0.03)
        assert sup.fault is None, (fault, sup.fault)
