# SPDX-License-Identifier: Apache-2.0
r"""``exca_eval campaign``: a Monte Carlo study over plants and controllers.

Envelopes (``--envelope``): ``wide``, the default, draws :data:`ENVELOPE`: the model's
parameters widened and the plant effects of :mod:`exca_plant_sim.effects` (valve edges,
deadbands, spool, friction law, air, hoses, pump, centres of mass), sensor errors and a
100 Hz bridge (:mod:`exca_plant_sim.bridge`), each plant a
:class:`~exca_plant_sim.corners.PlantSpec` (:meth:`EnvelopeDraw.spec`). Its plants come
in a training and a test set (``--set``) from disjoint seed streams
(:func:`plant_seed_sequence`); ``--corners`` runs the named corner plants instead.
``legacy`` draws :data:`RANGES` (and :data:`VALVE_RANGES` with ``--valve-draws``), whose
plants stay as they were; the seeds below are its.

Each of ``--plants`` N plants is drawn from the envelope; every controller runs on every
plant, with the same sensor-noise seed, the same reference (repeated leveling passes of
:class:`~exca_funnel_control.reference.leveling.LevelingPass`) and the same sandbag-like
payload. The controllers always use the nominal model; only the plant and the sensors vary.

The ranges and their reasons are data, here only: :data:`ENVELOPE` (wide), :data:`RANGES`
(legacy) and :data:`VALVE_RANGES` (legacy, ``--valve-draws``), each a tuple of
:class:`Range` in draw order; docs/campaign.md's tables are :func:`envelope_markdown` of
them (test_campaign checks).

The sensors sample at 200 Hz and the controller reads the newest *delivered* sample, so
a latency L ages the sample it uses by L rounded up to the 5 ms sample period. Before
t = 0 the sensors hold the samples they took of the resting arm (:func:`prime_sensors`),
so that the controller has a measurement at t = 0 whatever the latency.

Seeds: plant ``i`` of campaign seed ``s`` is drawn from
``numpy.random.SeedSequence(s).spawn(i + 1)[i]`` (built directly as
``SeedSequence(s, spawn_key=(i,))``), whose two children seed the parameter draws and the
sensor noise. A plant depends on (s, i) only: not on ``--plants``, the controllers or
the order in which runs finish; a run is reproducible on its own. The draws are taken in
the order of :data:`RANGES` (new parameters go at the end, so old plants stay the same).
Every controller of a plant sees the same noise sequence (common random numbers: the
differences between controllers are not noise-draw luck).

Output (``--out`` DIR):

* ``results.jsonl``: one JSON object per line and (plant, controller) run, in the order
  runs finish: ``campaign_seed``, ``plant`` (index), ``controller``, ``duration_s`` [s],
  ``params`` (the draws above plus ``noise_seed``, the integer seed of the sensor
  generator), ``deviation`` (the :class:`~exca_funnel_control.model.params.PlantDeviation` the
  plant ran with), ``sensors`` (its :class:`~exca_plant_sim.sensors.SensorSettings`),
  ``metrics`` (the object of
  :func:`~exca_funnel_control.evaluation.metrics.metrics_record`, scenario ``"campaign"``,
  seed = ``noise_seed``; null if the run raised), ``error`` (null, or
  ``"ExceptionType: message"`` if the run raised) and ``wall_s`` [s] (the whole run with
  its set-up). Non-finite numbers are written as null. An existing file is resumed: runs
  already in it are skipped (it must come from the same seed and duration).
* ``summary.md`` (also printed): per controller the runs, failed runs, breach rate (the
  fraction of completed runs with at least one funnel breach) and median / p90 / max of
  max |e| for boom and arm (deg); a diverged run (non-finite error) counts as +inf.
* ``summary.png``: box plots of max |e| and mean |e| (boom, arm; deg, log scale) per
  controller and the breach and failure rates.

Execution: :func:`~exca_funnel_control.evaluation.runner.run_all`, on a local process
pool (``--jobs``, default the usable cores) or, with ``--scheduler ADDRESS``, a running
Dask distributed cluster (``dask.distributed.Client(address)``), whose workers must have
this package installed; a run whose worker died is not written (a resume runs it again).
Dask rather than Ray:
it is a pinned dependency of this project already (requirements.txt) and Ray is not, it
runs plain picklable functions on a cluster a lab can start with ``dask scheduler`` /
``dask worker`` and no extra runtime, and the runs here are independent and coarse (about
a second each), which needs none of Ray's actors or object store. The parent process
alone writes the results file, so workers need no shared file system.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from exca_funnel_control.evaluation import runner
from exca_funnel_control.evaluation.closed_loop import prime_sensors  # noqa: F401  (re-exported)
from exca_funnel_control.model.params import PlantDeviation
from exca_plant_sim.corners import PlantSpec
from exca_plant_sim.scenario import PayloadEvent, Scenario
from exca_plant_sim.sensors import Sensors, SensorSettings

FloatArray = NDArray[np.float64]

#: name of the scenario in the metrics objects of a campaign
SCENARIO_NAME = 'campaign'
RESULTS_FILE = 'results.jsonl'
SUMMARY_MD = 'summary.md'
SUMMARY_PNG = 'summary.png'
DEFAULT_PLANTS = 200
DEFAULT_DURATION_S = 20.0

#: the sandbag-like payload: where and when its two halves are picked up (as ``sandbag``)
PAYLOAD_TIP_X_M = 1.9
PAYLOAD_SECOND_T_S = 13.0


@dataclass(frozen=True)
class Range:
    """Where one drawn parameter lies.

    ``[low, high]``, ``size`` values per plant, or one of ``choices`` (equally likely); ``why`` is
    its reason (the docs' envelope table).
    """

    name: str
    low: float = 0.0
    high: float = 0.0
    size: int = 1
    log: bool = False      # log-uniform instead of uniform
    choices: tuple[Any, ...] = ()
    unit: str = ''
    why: str = ''

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choices:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.log:
            v = np.exp(rng.uniform(math.log(self.low), math.log(self.high), self.size))
        else:
            v = rng.uniform(self.low, self.high, self.size)
        vals = tuple(float(x) for x in v)
        return vals if self.size > 1 else vals[0]


#: the legacy envelope (``--envelope legacy``), in draw order: new parameters go at the
#: end, so old plants stay the same. Factors multiply the nominal value of
#: config/excavator.yaml or of SensorSettings. docs/campaign.md's table is
#: :func:`envelope_markdown` of it (test_campaign checks).
RANGES: tuple[Range, ...] = (
    Range('mass_scale', 0.85, 1.15, size=3, unit='x, per link',
          why="hoses, pins, wear plates and weld repairs are not in the CAD masses, and "
          "machines of one series spread by about this much; each link's inertia is scaled "
          "by the same factor (same shape, heavier)"),
    Range('friction_scale', 0.7, 1.5, unit='x',
          why='seal friction changes by tens of per cent between cold oil and working '
          'temperature, and with seal wear; more sticking than modelled is the likelier and '
          'the harder case, so the range reaches further up'),
    Range('beta_e_scale', 0.7, 1.1, unit='x',
          why='entrained air and hose swelling only make the oil softer; the nominal 700 MPa '
          'is already an effective value, so there is little room above it and more below'),
    Range('valve_gain_scale', 0.9, 1.1, size=3, unit='x, per valve',
          why='flow tolerance of proportional valves of one type (datasheets give about '
          '+-10 % of nominal flow)'),
    Range('leakage_scale', 0.5, 3.0, log=True, unit='x (log-uniform)',
          why='piston-seal leakage grows by multiples with wear, and new seals leak less; '
          'a range of factors, so halving and doubling are equally likely'),
    Range('payload_kg', 0.0, 60.0, unit='kg',
          why="from an empty bucket up to two of the bench's 30 kg sandbags; half is picked "
          "up as the tip passes x = 1.9 m on the first stroke and half at t = 13 s, as in "
          "the sandbag scenario"),
    Range('noise_scale', 0.5, 1.5, unit='x datasheet',
          why='the datasheet +- figures (0.5 mm stroke, 0.07 MPa pressure) are bounds; '
          'filtering can make an installation quieter, and cable vibration and EMI noisier; '
          'one factor scales both'),
    Range('latency_s', 0.0, 0.010, unit='s',
          why='bus transport and ADC filtering, up to one control period (10 ms at 100 Hz)'),
)

#: drawn after :data:`RANGES` with ``--valve-draws`` (legacy envelope); without it they are
#: the evaluation plant's (closed_loop.PLANT_DEVIATION), so that no run has the
#: controller's own spool. docs/campaign.md's table is :func:`envelope_markdown` of it.
VALVE_RANGES: tuple[Range, ...] = (
    Range('deadband_V', 0.05, 0.25, unit='V',
          why="the spool's overlap as the command sees it: the machined overlap plus the "
          "amplifier's zero point, which a bench rarely measures. Half to 2.5 x the 0.1 V "
          "the controllers compensate, so both over- and under-compensation occur"),
    Range('spool_tau_scale', 0.8, 1.6, unit='x',
          why="the spool's time constant (nominal 10 ms) grows with cold oil, low pilot "
          "pressure and large steps; a warm valve can be a little faster than nominal"),
)


#: the deadband (V) the wide envelope's per-valve deadbands are scaled from
#: (``PlantDeviation.deadband_V``; each valve's ``PlantEffects.deadband_scale`` = d_i / it)
ENVELOPE_DEADBAND_REF_V = 0.3

#: the widened envelope (``--envelope wide``, the default), in draw order; the table of
#: docs/campaign.md is :func:`envelope_markdown` of it (test_campaign checks). Factors
#: multiply the nominal value of config/excavator.yaml or of SensorSettings.
ENVELOPE: tuple[Range, ...] = (
    Range('mass_scale', 0.8, 1.2, size=3, unit='x, per link',
          why='hoses, pins, wear plates and weld repairs are not in the CAD masses, and '
          'one machine series spreads by about this; inertia scaled alike'),
    Range('payload_kg', 0.0, 100.0, unit='kg',
          why="empty bucket up to a full one of wet soil on the bench's 0.1 m3 bucket class; "
          "half picked up as the tip passes x = 1.9 m, half at t = 13 s"),
    Range('beta_e_scale', 0.6, 1.2, unit='x',
          why='the nominal 700 MPa is an effective value; entrained air and hose swelling '
          'can nearly halve it (Jelali & Kroll 2003), a stiff steel-piped circuit is '
          'stiffer'),
    Range('air_fraction', 0.0, 0.01, unit='(fraction at 1 atm)',
          why='entrained air of a working circuit, 0-1 % by volume (Gholizadeh et al. '
          '2011): the bulk modulus then falls at low chamber pressure'),
    Range('hose_volume_m3', 0.0, 3.0e-4, size=3, unit='m3, per cylinder',
          why='hose between valve and cylinder: up to 0.3 L more per chamber (2 m of '
          '1/2 in hose) than the 0.3 L dead volume'),
    Range('edge_gain_PA', 0.75, 1.25, size=3, unit='x, per valve',
          why='flow gain spread between valves, with direction and temperature: +-20 % '
          'and more: a loop must keep its margin at 1.25 x'),
    Range('edge_gain_BT', 0.75, 1.25, size=3, unit='x, per valve', why='as edge_gain_PA'),
    Range('edge_gain_AT', 0.75, 1.25, size=3, unit='x, per valve', why='as edge_gain_PA'),
    Range('edge_gain_PB', 0.75, 1.25, size=3, unit='x, per valve', why='as edge_gain_PA'),
    Range('rod_edge_ratio', choices=(0.5, 1.0), unit='(either)',
          why="the 2:1 spool of the machine file or a symmetric spool (the paper's Eq. 9); "
          "the controller always assumes the file's 0.5"),
    Range('flow_max_lpm', 25.0, 80.0, size=3, unit='L/min, per valve',
          why='rated flow of a size-10 proportional valve (about 25-80 L/min at 10 bar '
          'per edge)'),
    Range('spool_tau_s', 0.005, 0.025, size=3, unit='s, per valve',
          why='spool lag of a direct-operated proportional valve, warm to cold oil and '
          'large steps'),
    Range('spool_model', choices=('first_order', 'second_order'), unit='(either)',
          why="a spool is a second-order system; the model's first-order lag is its "
          "low-frequency view"),
    Range('spool_wn_hz', 8.0, 30.0, unit='Hz',
          why='-90 deg frequency of such valves at large amplitude (datasheet Bode plots); '
          'used by the second-order spool only'),
    Range('deadband_V', 0.0, 0.3, size=3, unit='V, per valve',
          why="overlap plus amplifier zero, unknown to the controller unless commissioned "
          "(it compensates the machine file's 0.1 V)"),
    Range('deadband_asymmetry', -0.3, 0.3, size=3, unit='(fraction)',
          why='an amplifier zero offset shifts the overlap: d(1 + a) for u > 0, d(1 - a) '
          'for u < 0'),
    Range('coulomb_scale', 0.5, 2.0, unit='x',
          why='seal friction with temperature, wear and seal type'),
    Range('friction_law', choices=('tanh', 'lugre'), unit='(either)',
          why="the model's tanh law or LuGre stiction with a Stribeck exponential (another "
          "shape)"),
    Range('stiction_ratio', 1.0, 2.0, unit='x Coulomb',
          why='breakaway over Coulomb level of hydraulic seals; LuGre only'),
    Range('leakage_scale', 0.5, 3.0, log=True, unit='x (log-uniform)',
          why='piston-seal leakage grows by multiples with wear, new seals leak less'),
    Range('pump_flow_lpm', 30.0, 90.0, unit='L/min',
          why="fixed-displacement pump shared by the three valves: the bench's 20 cm3 "
          "pump at 1500 rpm gives 30 L/min"),
    Range('com_shift_x_m', -0.05, 0.05, size=3, unit='m, per link',
          why='where the mass really is: hoses, cylinders and repairs move the centre of '
          'mass by centimetres'),
    Range('com_shift_z_m', -0.05, 0.05, size=3, unit='m, per link', why='as com_shift_x_m'),
    Range('noise_scale', 0.5, 1.5, unit='x',
          why='the datasheet +- figures (0.5 mm, 0.07 MPa) are bounds: quieter filtered, '
          'noisier with cable vibration and EMI'),
    Range('latency_s', 0.0, 0.020, unit='s',
          why="bus transport, ADC filtering and a bridge's buffering: up to two control "
          "periods"),
    Range('pressure_offset_Pa', -5.0e4, 5.0e4, size=6, unit='Pa, per transducer',
          why='zero error of a 25 MPa transducer, 0.2 % FS'),
    Range('pressure_gain', 0.99, 1.01, size=6, unit='x, per transducer',
          why='span error of such a transducer, 1 %'),
    Range('stroke_resolution_m', choices=(0.0, 5.0e-5), unit='m (either)',
          why="a continuous stroke reading or one quantized at 0.05 mm (the emulator's)"),
    Range('bridge', choices=('none', '100hz'), unit='(either)',
          why="commands at once, or samples and commands through a 100 Hz bridge's "
          "zero-order hold (one tick late)"),
)

#: names of the wide envelope's plant sets: disjoint seed streams (see plant_seed_sequence)
PLANT_SETS = ('train', 'test')
_SET_KEY = {'train': 1, 'test': 2, 'corners': 3}
ENVELOPES = ('wide', 'legacy')


def envelope_markdown(ranges: Sequence[Range] | None = None) -> str:
    """Return ``ranges`` (default: the wide :data:`ENVELOPE`) as docs/campaign.md's table.

    test_campaign checks that the docs hold each.
    """
    lines = ['| parameter | range | unit | why |', '|---|---|---|---|']
    for r in ENVELOPE if ranges is None else ranges:
        if r.choices:
            rng = ' or '.join(f'{c:g}' if isinstance(c, float) else str(c) for c in r.choices)
        else:
            rng = f'{r.low:g} .. {r.high:g}'
        lines.append(f'| {r.name} | {rng} | {r.unit} | {r.why} |')
    return '\n'.join(lines) + '\n'


def range_list(ranges: Sequence[Range]) -> str:
    """``ranges`` in one line, for a ``--help`` text: ``name low-high unit; ...``."""
    return '; '.join(f'{r.name} {r.low:g}-{r.high:g} {r.unit}' for r in ranges)


def _fixed_deviation() -> tuple[float, float | None]:
    from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
    return PLANT_DEVIATION.spool_tau_scale, PLANT_DEVIATION.deadband_V


def plant_seed_sequence(campaign_seed: int, index: int,
                        plant_set: str | None = None) -> np.random.SeedSequence:
    """``SeedSequence(campaign_seed).spawn(index + 1)[index]``.

    Without spawning the others (the legacy envelope); for a set of the wide envelope (``train``,
    ``test``) or the corner plants' noise seeds, ``SeedSequence(campaign_seed, spawn_key=(k,
    index))`` with k = 1, 2, 3: streams disjoint from each other and from the legacy one.
    """
    if campaign_seed < 0 or index < 0:
        raise ValueError(f'campaign seed {campaign_seed} and plant index {index}: must be >= 0')
    if plant_set is None:
        return np.random.SeedSequence(campaign_seed, spawn_key=(index,))
    if plant_set not in _SET_KEY:
        raise ValueError(f'plant set = {plant_set!r}: must be one of {tuple(_SET_KEY)}')
    return np.random.SeedSequence(campaign_seed, spawn_key=(_SET_KEY[plant_set], index))


@dataclass(frozen=True)
class PlantDraw:
    """One drawn plant: the factors of :data:`RANGES` and the sensor-noise seed."""

    index: int
    mass_scale: tuple[float, float, float]
    friction_scale: float
    beta_e_scale: float
    valve_gain_scale: tuple[float, float, float]
    leakage_scale: float
    payload_kg: float
    noise_scale: float
    latency_s: float
    noise_seed: int
    deadband_V: float | None = None        # drawn with --valve-draws, else the fixed value
    spool_tau_scale: float | None = None

    def deviation(self) -> PlantDeviation:
        """Return the plant's deviation from the nominal machine (inertia scaled like mass)."""
        spool_tau_scale, deadband_V = _fixed_deviation()
        if self.deadband_V is not None:
            deadband_V = self.deadband_V
        if self.spool_tau_scale is not None:
            spool_tau_scale = self.spool_tau_scale
        return PlantDeviation(mass_scale=self.mass_scale, inertia_scale=self.mass_scale,
                              friction_scale=self.friction_scale,
                              beta_e_scale=self.beta_e_scale,
                              valve_gain_scale=self.valve_gain_scale,
                              leakage_scale=self.leakage_scale,
                              spool_tau_scale=spool_tau_scale, deadband_V=deadband_V)

    def sensor_settings(self) -> SensorSettings:
        nominal = SensorSettings()
        return SensorSettings(stroke_noise_m=nominal.stroke_noise_m * self.noise_scale,
                              pressure_noise_Pa=nominal.pressure_noise_Pa * self.noise_scale,
                              latency_s=self.latency_s)

    def params(self) -> dict[str, Any]:
        """Return the draws as written into ``results.jsonl`` (``params``).

        The valve draws only if they were drawn, so a default campaign's records stay as they were.
        """
        d = dataclasses.asdict(self)
        d.pop('index')
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()
                if not (k in ('deadband_V', 'spool_tau_scale') and v is None)}


def draw_plant(campaign_seed: int, index: int, valve: bool = False) -> PlantDraw:
    """Plant ``index`` of the campaign with seed ``campaign_seed`` (see the module docstring).

    ``valve``: draw the deadband and spool lag too (``--valve-draws``).
    """
    draw_seq, noise_seq = plant_seed_sequence(campaign_seed, index).spawn(2)
    rng = np.random.default_rng(draw_seq)
    values = {r.name: r.draw(rng) for r in RANGES + (VALVE_RANGES if valve else ())}
    noise_seed = int(noise_seq.generate_state(1, np.uint32)[0])
    return PlantDraw(index=index, noise_seed=noise_seed, **values)  # type: ignore[arg-type]


@dataclass(frozen=True)
class EnvelopeDraw:
    """One plant of the wide envelope: the values of :data:`ENVELOPE` and the noise seed."""

    index: int
    plant_set: str
    values: tuple[tuple[str, Any], ...]
    noise_seed: int

    def __getitem__(self, name: str) -> Any:
        return dict(self.values)[name]

    @property
    def payload_kg(self) -> float:
        return float(self['payload_kg'])

    def spec(self) -> PlantSpec:
        """Return the plant: deviation, effects, sensors and bridge.

        Payload: :func:`payload_scenario`.
        """
        from exca_plant_sim.bridge import BridgeSettings
        from exca_plant_sim.effects import PlantEffects
        v = dict(self.values)
        d_ref = ENVELOPE_DEADBAND_REF_V
        deviation = PlantDeviation(mass_scale=v['mass_scale'], inertia_scale=v['mass_scale'],
                                   beta_e_scale=v['beta_e_scale'],
                                   leakage_scale=v['leakage_scale'], deadband_V=d_ref)
        effects = PlantEffects(
            rod_edge_ratio=v['rod_edge_ratio'], edge_gain_PA=v['edge_gain_PA'],
            edge_gain_BT=v['edge_gain_BT'], edge_gain_AT=v['edge_gain_AT'],
            edge_gain_PB=v['edge_gain_PB'],
            deadband_scale=tuple(d / d_ref for d in v['deadband_V']),
            deadband_asymmetry=v['deadband_asymmetry'], flow_max_lpm=v['flow_max_lpm'],
            spool_tau_s=v['spool_tau_s'], spool_model=v['spool_model'],
            spool_wn_hz=v['spool_wn_hz'], friction_law=v['friction_law'],
            coulomb_scale=v['coulomb_scale'], stiction_ratio=v['stiction_ratio'],
            air_fraction=v['air_fraction'], hose_volume_m3=v['hose_volume_m3'],
            pump_flow_lpm=v['pump_flow_lpm'], com_shift_x_m=v['com_shift_x_m'],
            com_shift_z_m=v['com_shift_z_m'])
        nominal = SensorSettings()
        bridge = BridgeSettings() if v['bridge'] == '100hz' else None
        sensors = SensorSettings(
            rate_hz=bridge.rate_hz if bridge is not None else nominal.rate_hz,
            stroke_noise_m=nominal.stroke_noise_m * v['noise_scale'],
            pressure_noise_Pa=nominal.pressure_noise_Pa * v['noise_scale'],
            latency_s=v['latency_s'], stroke_resolution_m=v['stroke_resolution_m'],
            pressure_offset_Pa=v['pressure_offset_Pa'], pressure_gain=v['pressure_gain'])
        return PlantSpec(name=f'{self.plant_set}-{self.index}', deviation=deviation,
                         effects=effects, sensors=sensors, bridge=bridge)

    def params(self) -> dict[str, Any]:
        """Return the draws as written into ``results.jsonl`` (``params``), with ``noise_seed``."""
        return {**{k: list(v) if isinstance(v, tuple) else v for k, v in self.values},
                'noise_seed': self.noise_seed}


def draw_envelope(campaign_seed: int, index: int, plant_set: str) -> EnvelopeDraw:
    """Plant ``index`` of set ``plant_set`` (``train`` or ``test``) of the wide envelope."""
    if plant_set not in PLANT_SETS:
        raise ValueError(f'--set = {plant_set!r}: must be one of {PLANT_SETS}')
    draw_seq, noise_seq = plant_seed_sequence(campaign_seed, index, plant_set).spawn(2)
    rng = np.random.default_rng(draw_seq)
    values = tuple((r.name, r.draw(rng)) for r in ENVELOPE)
    noise_seed = int(noise_seq.generate_state(1, np.uint32)[0])
    return EnvelopeDraw(index, plant_set, values, noise_seed)


def corner_draw(campaign_seed: int, index: int) -> tuple[PlantSpec, int]:
    """Corner plant ``index`` (file order of config/plants/corners.yaml) and its noise seed."""
    from exca_plant_sim.corners import load_plants
    specs = list(load_plants().values())
    if not 0 <= index < len(specs):
        raise ValueError(f'corner plant index {index}: must be in [0, {len(specs)})')
    seq = plant_seed_sequence(campaign_seed, index, 'corners')
    return specs[index], int(seq.generate_state(1, np.uint32)[0])


def payload_scenario(payload_kg: float) -> Scenario:
    """Leveling passes with a sandbag-like payload: half at tip x < 1.9 m, half at 13 s."""
    if payload_kg <= 0.0:
        return Scenario(name=SCENARIO_NAME)
    half = 0.5 * payload_kg
    return Scenario(payloads=[PayloadEvent(half, tip_x_below_m=PAYLOAD_TIP_X_M),
                              PayloadEvent(half, t_s=PAYLOAD_SECOND_T_S)], name=SCENARIO_NAME)


def commissioned_deadband(draw: "PlantDraw") -> float:
    """Return the deadband (V) a user would configure for plant ``draw`` after the ramp test.

    :func:`~exca_funnel_control.evaluation.deadband_id.measured_deadband` on the drawn plant with
    its own sensors (noise, latency) and noise seed, empty bucket. Raises RuntimeError if the
    test stopped or found no breakaway.
    """
    from exca_funnel_control.evaluation.deadband_id import measured_deadband
    try:
        return measured_deadband(deviation=draw.deviation(), seed=draw.noise_seed,
                                 sensor_settings=draw.sensor_settings())
    except RuntimeError as exc:
        raise RuntimeError(f'plant {draw.index}: {exc}') from None


def commissioned_deadband_spec(spec: PlantSpec, noise_seed: int, max_s: float = 120.0
                               ) -> tuple[float, float, float]:
    """:func:`commissioned_deadband` for a :class:`~exca_plant_sim.corners.PlantSpec`.

    The ramp test of :mod:`~exca_funnel_control.evaluation.deadband_id` (its
    :class:`~exca_funnel_control.evaluation.deadband_id.DeadbandRamp`, fed as
    :func:`~exca_funnel_control.evaluation.deadband_id.identify_offline` feeds it) on the spec's
    plant with its effects, its sensors and, if it has one, through its bridge (each command one
    tick late); empty bucket. Each valve's estimate (V; the envelope draws each valve's
    deadband on its own, so one mean would over-compensate the valves below it);
    RuntimeError if the test stopped or found no breakaway.
    """
    from exca_funnel_control.evaluation.closed_loop import make_plant, start_state
    from exca_funnel_control.evaluation.deadband_id import DeadbandRamp, valve_estimates
    from exca_funnel_control.reference.leveling import LevelingPass
    from exca_plant_sim.bridge import CommandHold

    plant = make_plant(dataclasses.replace(spec, payload_kg=0.0))
    sensors = Sensors(plant.kin, spec.sensors, np.random.default_rng(noise_seed))
    x = start_state(plant, LevelingPass().q_start)
    test = DeadbandRamp()
    hold = CommandHold(spec.bridge) if spec.bridge is not None else None
    dt, t = sensors.period_s, 0.0
    while not test.done:
        if t > max_s:
            test.abort(f'not finished after {max_s:g} s')
            break
        m = sensors.sample(t, x)
        u = np.array(test.step(t, m.q))
        if hold is not None:
            hold.issue(t, u)
            u = hold.held(t)
        x = plant.step(t, x, u, dt)
        t += dt
    est = valve_estimates(test)
    if test.aborted is not None or est is None:
        raise RuntimeError(f"{spec.name}: ramp test: {test.aborted or 'no breakaway found'}")
    return est


def evaluate_plant(controller_name: str, deviation: PlantDeviation, payload_kg: float,
                   sensor_settings: SensorSettings, noise_seed: int,
                   duration_s: float, deadband_V: float | None = None,
                   gains_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:func:`~exca_funnel_control.evaluation.closed_loop.evaluate` on a given plant and sensors.

    Parameters
    ----------
    controller_name
        C1, C2, C3 or PID (nominal gains and model).
    deviation
        The plant's deviation from the nominal machine.
    payload_kg
        Total payload (kg) of :func:`payload_scenario`.
    sensor_settings
        Noise bounds and latency of the sensors.
    noise_seed
        Seed of the sensors' ``numpy.random.Generator``.
    duration_s
        Simulated time (s).
    deadband_V
        The measured deadband (V): the controller is commissioned with it
        (:func:`~exca_funnel_control.control.factory.make_controller`). None: it compensates
        the configured one (``hydraulics.deadband_V`` of ``config/excavator.yaml``).
    gains_overrides
        Gains fields set over the controller's defaults (``--gains``); None: none.

    Returns
    -------
    dict
        The metrics object (:func:`~exca_funnel_control.evaluation.metrics.metrics_record`),
        scenario ``"campaign"``, seed ``noise_seed``.
    """
    from exca_plant_sim.plant import ExcavatorPlant
    plant = ExcavatorPlant(deviation=deviation, scenario=payload_scenario(payload_kg))
    return _run_metrics(controller_name, plant, sensor_settings, None, noise_seed, duration_s,
                        deadband_V, gains_overrides)


def evaluate_spec(controller_name: str, spec: PlantSpec, payload_kg: float, noise_seed: int,
                  duration_s: float, deadband_V: Any = None,
                  gains_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run :func:`evaluate_plant` on the plant of a :class:`~exca_plant_sim.corners.PlantSpec`.

    Its effects, sensors and bridge; its own payload from t = 0 plus the sandbag-like
    ``payload_kg`` of :func:`payload_scenario`. Same arguments and metrics object.
    """
    from exca_funnel_control.evaluation.closed_loop import make_plant
    plant = make_plant(spec, payload_scenario(payload_kg))
    return _run_metrics(controller_name, plant, spec.sensors, spec.bridge, noise_seed,
                        duration_s, deadband_V, gains_overrides)


def _run_metrics(controller_name: str, plant: Any, sensor_settings: SensorSettings,
                 bridge: Any, noise_seed: int, duration_s: float, deadband_V: Any,
                 gains_overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """Run the closed loop of :func:`evaluate_plant` and :func:`evaluate_spec` on ``plant``.

    From rest at the leveling start; return its metrics object.
    """
    from exca_funnel_control.control.factory import make_controller
    from exca_funnel_control.evaluation.closed_loop import run_closed_loop, start_state
    from exca_funnel_control.evaluation.metrics import metrics_record
    from exca_funnel_control.reference.leveling import LevelingPass

    ref = LevelingPass()
    sensors = Sensors(plant.kin, sensor_settings, np.random.default_rng(noise_seed))
    controller = make_controller(controller_name, gains_overrides=gains_overrides,
                                 deadband_V=deadband_V)
    x0 = start_state(plant, ref.q_start)       # run_closed_loop primes the sensors
    t0 = time.perf_counter()
    trace = run_closed_loop(controller, plant, sensors, ref.sample, duration_s, x0,
                            bridge=bridge)
    wall = time.perf_counter() - t0
    err = trace.array('q') - trace.array('q_ref')
    return metrics_record(controller_name, SCENARIO_NAME, noise_seed, duration_s, err,
                          trace.array('F1_C1'), trace.array('u'), wall)


# --------------------------------------------------------------------------- one run

@dataclass(frozen=True)
class RunTask:
    """One (plant, controller) run: all a worker needs (it redraws the plant itself)."""

    campaign_seed: int
    plant: int
    controller: str
    duration_s: float
    valve: bool = False        # --valve-draws
    commission: bool = False   # --commissioned
    gains: tuple[tuple[str, Any], ...] = ()   # --gains, (field, value) pairs
    envelope: str = 'wide'     # --envelope: "wide" or "legacy" (RANGES)
    plant_set: str = 'test'    # --set: "train" or "test" (wide), "corners" (--corners)

    @property
    def key(self) -> tuple[int, str]:
        return self.plant, self.controller


def run_one(task: RunTask) -> dict[str, Any]:
    """Run ``task`` and return its ``results.jsonl`` record; never raises for a bad run.

    An exception of the run becomes ``error`` (text: some exceptions, FunnelBreach, do not
    survive pickling back to the parent) with ``metrics`` null.
    """
    if task.envelope != 'legacy':
        return _run_one_spec(task)
    t0 = time.perf_counter()
    draw = draw_plant(task.campaign_seed, task.plant, task.valve)
    deviation, sensors = draw.deviation(), draw.sensor_settings()
    record = _record_head(task, {
        'params': draw.params(), 'deviation': _as_jsonable(dataclasses.asdict(deviation)),
        'sensors': dataclasses.asdict(sensors)})
    try:
        deadband = None
        if task.commission:
            deadband = record['controller_deadband_V'] = commissioned_deadband(draw)
        record['metrics'] = evaluate_plant(task.controller, deviation, draw.payload_kg, sensors,
                                           draw.noise_seed, task.duration_s, deadband,
                                           dict(task.gains))
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        record['error'] = f'{type(exc).__name__}: {exc}'
    record['wall_s'] = time.perf_counter() - t0
    return record


def task_plant(task: RunTask) -> tuple[Any, PlantSpec, float, int]:
    """Return the plant of a wide-envelope or corner task.

    That is (draw or None, spec, sandbag payload (kg), noise seed).
    """
    if task.plant_set == 'corners':
        spec, noise_seed = corner_draw(task.campaign_seed, task.plant)
        return None, spec, 0.0, noise_seed
    draw = draw_envelope(task.campaign_seed, task.plant, task.plant_set)
    return draw, draw.spec(), draw.payload_kg, draw.noise_seed


def _run_one_spec(task: RunTask) -> dict[str, Any]:
    """:func:`run_one` for the wide envelope and the corner plants."""
    t0 = time.perf_counter()
    record = _record_head(task, {'envelope': task.envelope, 'set': task.plant_set,
                                 'params': None, 'plant_spec': None})
    try:
        draw, spec, payload, noise_seed = task_plant(task)
        record['params'] = (draw.params() if draw is not None
                            else {'name': spec.name, 'noise_seed': noise_seed})
        record['plant_spec'] = spec.summary()
        deadband = None
        if task.commission:
            deadband = record['controller_deadband_V'] = commissioned_deadband_spec(
                spec, noise_seed)
        record['metrics'] = evaluate_spec(task.controller, spec, payload, noise_seed,
                                          task.duration_s, deadband, dict(task.gains))
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        record['error'] = f'{type(exc).__name__}: {exc}'
    record['wall_s'] = time.perf_counter() - t0
    return record


def _record_head(task: RunTask, fields: Mapping[str, Any]) -> dict[str, Any]:
    """Return a ``results.jsonl`` record before its run.

    The task, ``fields``, no metrics or error yet, and the commissioning and gains entries the
    task's options add.
    """
    record: dict[str, Any] = {
        'campaign_seed': task.campaign_seed, 'plant': task.plant, 'controller': task.controller,
        'duration_s': float(task.duration_s), **fields, 'metrics': None, 'error': None}
    if task.commission:
        record['commissioned'] = True
        record['controller_deadband_V'] = None
        record['commissioned_gains'] = _commissioned_gains(task.controller)
    if task.gains:
        record['gains_overrides'] = _as_jsonable(dict(task.gains))
    return record


def _as_jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# --------------------------------------------------------------------------- results file

def read_results(path: Path) -> list[dict[str, Any]]:
    """Return the records of ``path`` (none if it does not exist).

    A line that is not a JSON object (a run cut off while being written) is dropped and the
    file rewritten without it, so that appending goes on at a line start.
    """
    if not path.exists():
        return []
    good, bad = [], 0
    text = path.read_text(encoding='utf-8')
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(rec, dict) and {'plant', 'controller'} <= rec.keys():
            good.append(rec)
        else:
            bad += 1
    if bad or (text and not text.endswith('\n')):
        if bad:
            print(f'warning: {path}: dropped {bad} unreadable line(s)', file=sys.stderr)
        _rewrite(path, good)
    return good


def _rewrite(path: Path, records: Sequence[Mapping[str, Any]]) -> None:
    tmp = path.with_suffix(path.suffix + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as fh:
        for r in records:
            fh.write(_dumps(r) + '\n')
    os.replace(tmp, path)


def _dumps(record: Mapping[str, Any]) -> str:
    from exca_funnel_control.evaluation.report import json_safe
    return json.dumps(json_safe(record), allow_nan=False)


def _commissioned_gains(controller: str) -> dict[str, Any]:
    """Return the gains a commissioned ``controller`` takes, as written into ``results.jsonl``."""
    from exca_funnel_control.control.factory import COMMISSIONED_GAINS
    return _as_jsonable(COMMISSIONED_GAINS.get(controller, {}))


def gains_pairs(overrides: Mapping[str, Any] | None) -> tuple[tuple[str, Any], ...]:
    """``--gains`` as sorted (field, value) pairs, lists made tuples (a frozen task's)."""
    return tuple(sorted((str(k), tuple(v) if isinstance(v, list) else v)
                        for k, v in (overrides or {}).items()))


def check_gains(overrides: Mapping[str, Any], controllers: Sequence[str],
                commission: bool) -> None:
    """ValueError naming ``--gains`` unless every controller takes ``overrides``."""
    from exca_funnel_control.control.factory import default_gains
    for c in controllers:
        try:
            default_gains(c, commission, **dict(gains_pairs(overrides)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f'--gains: not for {c}: {exc}') from None


def _check_resumable(records: Sequence[Mapping[str, Any]], path: Path, campaign_seed: int,
                     duration_s: float, valve: bool = False, commission: bool = False,
                     gains: Mapping[str, Any] | None = None, envelope: str = 'legacy',
                     plant_set: str = 'test') -> None:
    """Refuse a results file of another campaign.

    Another seed, duration, envelope and set, ranges, commissioning or gains.
    """
    draws: dict[int, dict[str, Any]] = {}
    want = _as_jsonable(dict(gains_pairs(gains)))
    for r in records:
        r_env = r.get('envelope', 'legacy')
        r_set = r.get('set') if r_env != 'legacy' else None
        if r_env != envelope or (envelope != 'legacy' and r_set != plant_set):
            raise ValueError(f'{path} holds runs of --envelope {r_env}'
                             + (f' --set {r_set}' if r_set else '') + f', not --envelope '
                             f'{envelope}' + (f' --set {plant_set}' if envelope != 'legacy'
                                               else '') + ': use another --out')
        if r.get('gains_overrides', {}) != want:
            raise ValueError(f"{path} holds runs with --gains {r.get('gains_overrides', {})}, "
                             f"not {want}: give the same options to resume it, or another "
                             "--out")
        if bool(r.get('commissioned', False)) != commission:
            raise ValueError(f"{path} holds runs {'with' if r.get('commissioned') else 'without'}"
                             " --commissioned: give the same options to resume it, or "
                             "another --out")
        if commission and r.get('commissioned_gains') != _commissioned_gains(r['controller']):
            raise ValueError(f"{path} holds commissioned runs with other gains "
                             f"({r.get('commissioned_gains', 'the deadband alone')} for "
                             f"{r['controller']}) than control.factory.COMMISSIONED_GAINS: "
                             "resume it with the version that wrote it, or use another --out")
        if r.get('campaign_seed') != campaign_seed or r.get('duration_s') != duration_s:
            raise ValueError(
                f"{path} holds runs of --seed {r.get('campaign_seed')} --duration "
                f"{r.get('duration_s')}, not --seed {campaign_seed} --duration {duration_s:g}: "
                "give the same options to resume it, or another --out")
        i = int(r['plant'])
        if i not in draws:
            if envelope == 'legacy':
                draws[i] = draw_plant(campaign_seed, i, valve).params()
            else:
                draw, spec, _, seed = task_plant(RunTask(campaign_seed, i, '', duration_s,
                                                         envelope=envelope,
                                                         plant_set=plant_set))
                draws[i] = (json.loads(_dumps(draw.params())) if draw is not None
                            else {'name': spec.name, 'noise_seed': seed})
        if r.get('params') != draws[i]:
            raise ValueError(f'{path}: plant {i} was drawn with other parameters than this '
                             'run draws (other ranges, or --valve-draws given to one and not '
                             'the other): use another --out')


# --------------------------------------------------------------------------- campaign

@dataclass
class CampaignResult:
    """What :func:`run_campaign` did: the records of the requested runs and the counts."""

    records: list[dict[str, Any]]
    n_requested: int
    n_skipped: int
    n_run: int
    lost: list[str]          # runs whose worker died: not written, run again on resume
    wall_s: float


def run_campaign(out: Path, n_plants: int, campaign_seed: int, duration_s: float,
                 controllers: Sequence[str], jobs: int = 1, scheduler: str | None = None,
                 progress: bool = True, valve: bool = False,
                 commission: bool = False,
                 gains: Mapping[str, Any] | None = None, envelope: str = 'wide',
                 plant_set: str = 'test') -> CampaignResult:
    """Run the missing (plant, controller) runs and append them to ``out/results.jsonl``.

    ``jobs`` = 1 runs in this process, more on a local process pool; ``scheduler`` (an
    address) sends the runs to a Dask cluster instead. ``valve``: draw each plant's
    deadband and spool lag too (:data:`VALVE_RANGES`); ``commission``: the controllers
    compensate the deadband the ramp test measures on each plant
    (:func:`commissioned_deadband`) instead of the configured one. ``gains``: fields
    set over every controller's default gains (``--gains``). ``envelope``: ``"wide"``
    (:data:`ENVELOPE`, plants of ``plant_set`` ``"train"`` or ``"test"``, or the corner
    plants with ``plant_set="corners"``) or ``"legacy"`` (:data:`RANGES`, and
    :data:`VALVE_RANGES` with ``valve``).
    """
    check_envelope(envelope, plant_set, valve, commission)
    if gains:
        check_gains(gains, controllers, commission)
    client = runner.connect(scheduler) if scheduler else None
    try:
        return _run_campaign(out, n_plants, campaign_seed, duration_s, controllers, jobs,
                             client, progress, valve, commission, gains_pairs(gains),
                             envelope, plant_set)
    finally:
        if client is not None:
            client.close()


def check_envelope(envelope: str, plant_set: str, valve: bool, commission: bool) -> None:
    """ValueError naming the option unless the envelope options go together."""
    if envelope not in ENVELOPES:
        raise ValueError(f'--envelope = {envelope!r}: must be one of {ENVELOPES}')
    if envelope == 'wide':
        if plant_set not in PLANT_SETS + ('corners',):
            raise ValueError(f'--set = {plant_set!r}: must be one of {PLANT_SETS}')
        if valve:
            raise ValueError('--valve-draws: only with --envelope legacy (the wide envelope '
                             'draws the valves)')


def _run_campaign(out: Path, n_plants: int, campaign_seed: int, duration_s: float,
                  controllers: Sequence[str], jobs: int, client: Any,
                  progress: bool, valve: bool, commission: bool,
                  gains: tuple[tuple[str, Any], ...] = (), envelope: str = 'wide',
                  plant_set: str = 'test') -> CampaignResult:
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS_FILE
    existing = read_results(path)
    _check_resumable(existing, path, campaign_seed, duration_s, valve, commission, dict(gains),
                     envelope, plant_set)
    done: dict[tuple[int, str], dict[str, Any]] = {}
    for r in existing:
        done.setdefault((int(r['plant']), str(r['controller'])), r)
    wanted = [RunTask(campaign_seed, i, c, duration_s, valve, commission, gains, envelope,
                      plant_set)
              for i in range(n_plants) for c in controllers]
    todo = [t for t in wanted if t.key not in done]

    t0 = time.perf_counter()
    lost: list[str] = []
    if todo:
        _consume(runner.run_all(run_one, todo, jobs, client), path, done, lost, len(todo),
                 progress)
    wall = time.perf_counter() - t0
    records = [done[t.key] for t in wanted if t.key in done]
    return CampaignResult(records, len(wanted), len(wanted) - len(todo), len(todo) - len(lost),
                          lost, wall)


def _consume(outcomes: Iterable[runner.Outcome], path: Path,
             done: dict[tuple[int, str], dict[str, Any]], lost: list[str], total: int,
             progress: bool) -> None:
    """Append each run's record as it ends.

    A run without one (its worker died, or :func:`run_one` raised) is ``lost``: not written, so a
    resume runs it again.
    """
    from tqdm import tqdm

    failed = 0
    with open(path, 'a', encoding='utf-8') as fh, \
            tqdm(total=total, unit='run', desc='campaign', file=sys.stderr, disable=not progress,
                 mininterval=0.5, dynamic_ncols=True) as bar:
        for task, record, lost_why in outcomes:
            if record is None:
                lost.append(f'plant {task.plant} {task.controller}: {lost_why}')
            else:
                # flushed per run: a campaign cut short resumes from what is on disk
                fh.write(_dumps(record) + '\n')
                fh.flush()
                done[task.key] = record
                failed += record['error'] is not None
            bar.update(1)
            bar.set_postfix(failed=failed, lost=len(lost), refresh=False)


# --------------------------------------------------------------------------- summary

SUMMARY_JOINTS = ('boom', 'arm')


def _stat(record: Mapping[str, Any], joint: str, key: str) -> float:
    """Return a joint statistic of a completed run; a null / non-finite one (diverged) is +inf."""
    from exca_funnel_control.evaluation.report import worst_if_diverged
    return worst_if_diverged(record['metrics']['joints'][joint][key])


def percentile(values: Sequence[float], p: float) -> float:
    """Numpy's default (linear) percentile, where +inf values (diverged runs) sort last.

    ``numpy.percentile`` gives NaN as soon as it touches an inf (0 * inf), even at an
    exact order statistic; here an interpolation towards an inf is inf.
    """
    v = sorted(float(x) for x in values)
    if not v:
        return math.nan
    pos = p / 100.0 * (len(v) - 1)
    lo, frac = int(math.floor(pos)), pos - math.floor(pos)
    if frac == 0.0:
        return v[lo]
    a, b = v[lo], v[lo + 1]
    return math.inf if math.isinf(b) else a + frac * (b - a)


def _quantiles(values: Sequence[float]) -> tuple[float, float, float]:
    """Median, p90 and max (NaN for no values)."""
    return percentile(values, 50.0), percentile(values, 90.0), percentile(values, 100.0)


def completed(records: Sequence[Mapping[str, Any]], controller: str) -> list[Mapping[str, Any]]:
    """Return the runs of ``controller`` that ended with a metrics object (did not raise)."""
    return [r for r in records if r['controller'] == controller and r.get('error') is None
            and r.get('metrics') is not None]


def summarise(records: Sequence[Mapping[str, Any]],
              controllers: Sequence[str]) -> list[dict[str, Any]]:
    """One row per controller: runs, failed, breach rate, quantiles of max |e| (deg)."""
    rows = []
    for c in controllers:
        mine = [r for r in records if r['controller'] == c]
        ok = completed(mine, c)
        breached = sum(1 for r in ok if (r['metrics']['funnel_breaches'] or 0) > 0)
        row: dict[str, Any] = {'controller': c, 'runs': len(mine), 'failed': len(mine) - len(ok),
                               'breach_rate': breached / len(ok) if ok else math.nan}
        for j in SUMMARY_JOINTS:
            row[j] = _quantiles([_stat(r, j, 'max_abs_deg') for r in ok])
        rows.append(row)
    return rows


def _fmt(x: float, digits: int = 3) -> str:
    if math.isnan(x):
        return '-'
    return 'inf' if math.isinf(x) else f'{x:.{digits}f}'


def set_label(envelope: str, plant_set: str) -> str:
    """Which plants a table is about, as its heading says it."""
    if envelope == 'legacy':
        return 'legacy envelope (RANGES), one set: neither a training nor a test set'
    if plant_set == 'corners':
        return 'the corner plants of config/plants/corners.yaml'
    return (f"{'TRAINING' if plant_set == 'train' else 'TEST'} set of the wide envelope "
            f"(--set {plant_set})")


def summary_markdown(rows: Sequence[Mapping[str, Any]], n_plants: int, campaign_seed: int,
                     duration_s: float, valve: bool = False, commission: bool = False,
                     gains: Mapping[str, Any] | None = None, envelope: str = 'legacy',
                     plant_set: str = 'test') -> str:
    """Write ``summary.md``: the per-controller table of :func:`summarise`.

    It is headed by the set of plants it is about (:func:`set_label`).
    """
    head = ('| controller | runs | failed | breach rate | '
            + ' | '.join(f'{j} max abs error (deg) median / p90 / max' for j in SUMMARY_JOINTS)
            + ' |')
    if envelope == 'legacy':
        drawn = ('plant parameters and sensor noise and latency drawn from the legacy ranges '
                 'of docs/campaign.md'
                 + (", and the valves' deadband and spool lag too (--valve-draws)" if valve
                    else "; deadband and spool lag fixed at the evaluation plant's"))
    elif plant_set == 'corners':
        drawn = 'the named corner plants (config/plants/corners.yaml), one run each'
    else:
        drawn = ('plants drawn from the wide envelope of docs/campaign.md (plant effects, '
                 'sensors and bridge included)')
    lines = [
        f'# Campaign summary: {set_label(envelope, plant_set)}',
        '',
        f'{n_plants} plants, campaign seed {campaign_seed}, {duration_s:g} s each: repeated '
        'leveling passes with a sandbag-like payload, ' + drawn
        + ('. The controllers compensate the deadband the ramp test measured on each '
           'plant (--commissioned).' if commission else '.')
        + (' Gains set over the defaults (--gains): '
           f'{json.dumps(_as_jsonable(dict(gains_pairs(gains))))}.' if gains else ''),
        "Breach rate: fraction of completed runs with at least one funnel breach (a control "
        "step with |e| >= F1 of C1's funnel on any joint). Failed runs raised an exception "
        "and are left out of the other columns; inf marks a diverged run.",
        '',
        head,
        '|---|---|---|---|' + '---|' * len(SUMMARY_JOINTS),
    ]
    for r in rows:
        cells = [' / '.join(_fmt(v) for v in r[j]) for j in SUMMARY_JOINTS]
        rate = '-' if math.isnan(r['breach_rate']) else f"{r['breach_rate']:.3f}"
        lines.append(f"| {r['controller']} | {r['runs']} | {r['failed']} | {rate} | "
                     + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def write_summary_figure(path: Path, records: Sequence[Mapping[str, Any]],
                         controllers: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """``summary.png``: box plots of max / mean |e| (boom, arm) and breach / failure rates."""
    from matplotlib.figure import Figure  # lazy: the core does not need matplotlib

    from exca_funnel_control.evaluation.report import colour

    fig = Figure(figsize=(13.0, 7.0), dpi=120, layout='constrained')
    axes = fig.subplot_mosaic([['boom_max', 'arm_max', 'rate'], ['boom_mean', 'arm_mean', 'rate']])
    jitter = np.random.default_rng(0)   # only spreads the dots sideways
    for joint in SUMMARY_JOINTS:
        for key, what in (('max_abs_deg', 'max'), ('mean_abs_deg', 'mean')):
            ax = axes[f'{joint}_{what}']
            data, labels = [], []
            for c in controllers:
                ok = completed(records, c)
                vals = np.array([_stat(r, joint, key) for r in ok])
                fin = vals[np.isfinite(vals) & (vals > 0.0)]
                data.append(fin)
                n_div = int(np.sum(~np.isfinite(vals)))
                labels.append(c if n_div == 0 else f'{c}\n({n_div} diverged)')
            pos = np.arange(1, len(controllers) + 1)
            if any(d.size for d in data):
                ax.boxplot([d if d.size else [np.nan] for d in data], positions=pos,
                           widths=0.55, showfliers=False)
                for p, d, c in zip(pos, data, controllers):
                    ax.plot(p + jitter.uniform(-0.15, 0.15, d.size), d, '.', alpha=0.5,
                            markersize=4, color=colour(c, list(controllers)))
                ax.set_yscale('log')
            ax.set_xticks(pos, labels)
            ax.set_ylabel(f'{joint} {what} |e| [deg, log]')
            ax.set_title(f'{joint.capitalize()}: {what} |e| per run')
            ax.grid(True, axis='y', alpha=0.3, which='both')
    ax = axes['rate']
    pos = np.arange(len(rows))
    breach = [0.0 if math.isnan(r['breach_rate']) else r['breach_rate'] for r in rows]
    fail = [r['failed'] / r['runs'] if r['runs'] else 0.0 for r in rows]
    ax.bar(pos - 0.2, breach, 0.4, label='breach rate (completed runs)',
           color=[colour(r['controller'], list(controllers)) for r in rows])
    ax.bar(pos + 0.2, fail, 0.4, label='failed runs', color='0.6', hatch='//')
    ax.set_xticks(pos, [r['controller'] for r in rows])
    ax.set_ylim(0.0, 1.05)
    ax.set_ylabel('fraction of runs')
    ax.set_title('Funnel breach and failure rate')
    ax.legend(loc='upper left', fontsize='small')
    ax.grid(True, axis='y', alpha=0.3)
    n = max((r['runs'] for r in rows), default=0)
    fig.suptitle(f'Campaign: {n} plants per controller')
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


# --------------------------------------------------------------------------- CLI

def _cmd_campaign(args: Any) -> int:
    from exca_funnel_control.evaluation import options as opt
    opt.check_duration(args.duration)
    names = opt.parse_controllers(args.controllers)
    if args.plants < 1:
        raise ValueError(f'--plants = {args.plants}: must be >= 1')
    if args.seed < 0:
        raise ValueError(f'--seed = {args.seed}: must be >= 0')
    jobs = opt.jobs(args.jobs)
    if args.scheduler and args.jobs is not None:
        print("note: --jobs is ignored with --scheduler (the cluster's workers run the runs)",
              file=sys.stderr)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f'--out = {str(out)!r}: exists and is not a directory')
    where = f'Dask scheduler {args.scheduler}' if args.scheduler else (
        f'{jobs} local worker process(es)' if jobs > 1 else 'this process')

    gains = opt.parse_gains(args.gains)
    plant_set = 'corners' if args.corners else args.set
    if args.corners:
        if args.envelope != 'wide':
            raise ValueError('--corners: not with --envelope legacy')
        from exca_plant_sim.corners import plant_names
        args.plants = len(plant_names())
    result = run_campaign(out, args.plants, args.seed, args.duration, names, jobs=jobs,
                          scheduler=args.scheduler, progress=not args.no_progress,
                          valve=args.valve_draws, commission=args.commissioned, gains=gains,
                          envelope=args.envelope, plant_set=plant_set)
    print(f'campaign: {result.n_requested} runs requested, {result.n_skipped} already in '
          f'{out / RESULTS_FILE}, {result.n_run} run on {where} in {result.wall_s:.1f} s wall')
    rows = summarise(result.records, names)
    table = summary_markdown(rows, args.plants, args.seed, args.duration, args.valve_draws,
                             args.commissioned, gains, args.envelope, plant_set)
    (out / SUMMARY_MD).write_text(table, encoding='utf-8')
    print(table)
    print(f'wrote {out / SUMMARY_MD}')
    if result.records and args.figures:
        print(f'wrote {write_summary_figure(out / SUMMARY_PNG, result.records, names, rows)}')
    walls = [r['wall_s'] for r in result.records if r.get('wall_s')]
    if walls:
        print(f'per run: mean {np.mean(walls):.2f} s, max {np.max(walls):.2f} s wall '
              f'({args.duration:g} s simulated)')
    failed = [r for r in result.records if r.get('error') is not None]
    for r in failed[:10]:
        print(f"exca_eval campaign: plant {r['plant']} {r['controller']} failed: {r['error']}",
              file=sys.stderr)
    if len(failed) > 10:
        print(f'exca_eval campaign: ... {len(failed) - 10} more failed runs in '
              f'{out / RESULTS_FILE}', file=sys.stderr)
    for msg in result.lost:
        print(f'exca_eval campaign: lost (worker died, not written; re-run to retry): {msg}',
              file=sys.stderr)
    return 1 if failed or result.lost else 0


def configure(p: Any) -> None:
    """``exca_eval campaign`` (cli.COMMANDS)."""
    from exca_funnel_control.evaluation import options as opt
    p.description = (
        "Draw --plants plants and run every controller on each, on repeated leveling passes "
        "with a sandbag-like payload. By default (--envelope wide) the plants come from the "
        "wide envelope (docs/campaign.md: rescaled parameters and the plant effects the "
        "controllers' model lacks, sensor errors, a 100 Hz bridge), in a training or a test "
        "set (--set); --corners runs the named corner plants. --envelope legacy draws the "
        f"earlier ranges: {range_list(RANGES)}. Writes into DIR: results.jsonl (one JSON "
        "object per (plant, controller) run: campaign_seed, plant, controller, duration_s, "
        "params, deviation, sensors, metrics (the metrics object of exca_eval run, or null), "
        "error (null or the exception), wall_s), summary.md (per controller: breach rate, "
        "median / p90 / max of boom and arm max |e| [deg]; also printed) and summary.png. "
        "An existing results.jsonl is resumed: runs already in it are skipped. Exit status "
        "1 if a run failed (recorded with its error).")
    p.epilog = opt.example('campaign --plants 20 --set train --out campaign_train',
                           'campaign --corners --out campaign_corners')
    p.add_argument('--plants', type=int, default=DEFAULT_PLANTS, metavar='N',
                   help=f'number of plants drawn (default {DEFAULT_PLANTS})')
    opt.add_seed(p, 'campaign seed: plant i is drawn from SeedSequence(seed).spawn()[i]')
    opt.add_duration(p, DEFAULT_DURATION_S, 'two leveling passes out and back, both payload '
                     'halves picked up')
    opt.add_controllers(p)
    opt.add_out_dir(p, holds='an existing results.jsonl in it is resumed')
    opt.add_jobs(p, 'ignored with --scheduler')
    p.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run on a Dask distributed cluster at ADDRESS (e.g. tcp://host:8786) '
                   'instead of the local pool; its workers need this package installed')
    p.add_argument('--valve-draws', action='store_true',
                   help=f"--envelope legacy: draw each plant's {range_list(VALVE_RANGES)} too "
                   "(against the 0.1 V the controllers compensate and the nominal 10 ms "
                   "spool); by default they are the evaluation plant's (0.15 V, 1.3 x)")
    opt.add_commissioned(p, 'each plant before its runs (its sensors, empty bucket)')
    opt.add_gains(p, 'Written into each record as gains_overrides; a campaign is '
                  'resumed only with the same --gains')
    p.add_argument('--envelope', choices=ENVELOPES, default='wide',
                   help='wide (default): the widened envelope with the plant effects, '
                   'sensor errors and the 100 Hz bridge (docs/campaign.md); legacy: the '
                   'earlier ranges (RANGES), whose plants and figures stay reproducible')
    p.add_argument('--set', choices=PLANT_SETS, default='test',
                   help='wide envelope: which plants, drawn from disjoint seed streams: '
                   'train (tune on these) or test (report these; default). Every summary '
                   'says which')
    opt.add_figures(p, f'{SUMMARY_PNG} (the error distributions)')
    p.add_argument('--corners', action='store_true',
                   help='run the named corner plants of config/plants/corners.yaml instead '
                   'of drawn ones (--plants is then their number)')
    p.add_argument('--no-progress', action='store_true',
                   help='no progress bar (default: a tqdm bar on stderr)')
    p.set_defaults(func=_cmd_campaign)
