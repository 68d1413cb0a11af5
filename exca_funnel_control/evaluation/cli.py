# SPDX-License-Identifier: Apache-2.0
"""``exca_eval``: offline studies of the plant and the controllers.

The subcommands are the table :data:`COMMANDS`: a name, the line ``exca_eval --help``
shows, and the function (in the module that runs the subcommand) that adds its options,
description, example and handler to its parser. Options several subcommands share are
declared once, in :mod:`.options`; runs of ``compare``, ``seeds`` and ``campaign`` go
through :mod:`.runner`. Exit status: 0 success, 1 a run failed (message on stderr),
2 bad input.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import sys
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from exca_funnel_control.evaluation import closed_loop
from exca_funnel_control.evaluation import options as opt
from exca_funnel_control.evaluation.options import check_duration, parse_controllers
from exca_funnel_control.evaluation.runner import run_all


def _cmd_open_loop(args: argparse.Namespace) -> int:
    from exca_plant_sim.openloop import run_open_loop
    data = run_open_loop(np.array(args.q0), np.array(args.volts), args.duration, seed=args.seed,
                         noise=not args.no_noise)
    opt.write_json(args.json, data)
    q_end = np.degrees(np.array(data['q'][-1]))
    print(f"t = {data['t'][-1]:.3f} s: q = [{q_end[0]:.3f}, {q_end[1]:.3f}, {q_end[2]:.3f}] deg")
    return 0


def _configure_open_loop(p: argparse.ArgumentParser) -> None:
    p.description = ('Start the simulated plant at rest (hydrostatic equilibrium, valves '
                     'centred) at pose q0, apply constant valve voltages from t = 0 and write '
                     'the response sampled at the sensor rate (200 Hz) as JSON with keys t '
                     '[s], q [rad], qd [rad/s], q_measured [rad], pressures_Pa [Pa: boom cap, '
                     'boom rod, arm cap, arm rod, bucket cap, bucket rod], volts [V]. Values '
                     'are true plant values unless the key says measured.')
    p.epilog = opt.example('open-loop --q0 0.5 -1.0 -1.0 --volts 1 0 0 --duration 2 '
                        '--json open_loop.json')
    p.add_argument('--q0', nargs=3, type=float, required=True, metavar=('Q1', 'Q2', 'Q3'),
                   help='initial joint angles boom, arm, bucket [rad]')
    p.add_argument('--volts', nargs=3, type=float, required=True, metavar=('U1', 'U2', 'U3'),
                   help='valve voltages boom, arm, bucket [V], limited to +-10 V')
    opt.add_duration(p, required=True)
    opt.add_seed(p)
    opt.add_no_noise(p)
    opt.add_json(p)
    p.set_defaults(func=_cmd_open_loop)


@dataclass(frozen=True)
class Command:
    """One ``exca_eval`` subcommand.

    Its name, its line in ``exca_eval --help`` and ``configure`` (``module:function``), which gets
    the subcommand's parser and adds the options, description, example (``epilog``) and handler
    (``func``). Imported only when the parser is built, so that ``--help`` needs no ROS.
    """

    name: str
    summary: str
    configure: str


_HERE = 'exca_funnel_control.evaluation'

#: the subcommands of ``exca_eval``, in the order ``--help`` lists them
COMMANDS: tuple[Command, ...] = (
    Command('open-loop', 'the plant alone under constant valve voltages',
            f'{_HERE}.cli:_configure_open_loop'),
    Command('run', 'one controller on one scenario: metrics as JSON',
            f'{_HERE}.cli:_configure_run'),
    Command('compare', 'every controller on one scenario: metrics, table, figures',
            f'{_HERE}.cli:_configure_compare'),
    Command('seeds', 'every controller over several noise seeds: the spread',
            f'{_HERE}.cli:_configure_seeds'),
    Command('deadband', "the valves' deadband by a slow ramp (simulated or --ros)",
            f'{_HERE}.cli:_configure_deadband'),
    Command('commission', 'measure the machine and write a machine file',
            f'{_HERE}.cli:_configure_commission'),
    Command('bench', 'speed: step time, DDS latency and jitter, realtime factors',
            f'{_HERE}.bench:configure_bench'),
    Command('soak', 'hours of simulated leveling passes: drift and memory',
            f'{_HERE}.bench:configure_soak'),
    Command('demo', 'the two ROS 2 nodes over DDS: metrics, figures, a bag',
            f'{_HERE}.demo:configure'),
    Command('campaign', 'Monte Carlo over drawn plants x controllers',
            f'{_HERE}.campaign:configure'),
)


class _Formatter(argparse.HelpFormatter):
    """Descriptions wrapped to the terminal.

    Text with line breaks (the examples, bench's description) kept as written.
    """

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction):
            # argparse measures the command names without the indent it prints them with
            self._action_max_length += 2

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if '\n' in text:
            return ''.join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog='exca_eval', formatter_class=lambda prog: _Formatter(prog, max_help_position=18),
        description='Offline studies of the excavator plant and its controllers.',
        epilog="exit status: 0 success, 1 a run failed (message on stderr), 2 bad input\n"
               "each command's options, units and an example: exca_eval COMMAND --help")
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for c in COMMANDS:
        p = sub.add_parser(c.name, help=c.summary, formatter_class=_Formatter)
        module, function = c.configure.split(':')
        getattr(importlib.import_module(module), function)(p)
    return parser


# --------------------------------------------------------------------------- run, compare

#: largest ``--sensor-latency`` (s): far beyond any stale_timeout, a typo guard
MAX_SENSOR_LATENCY_S = 1.0


@dataclass(frozen=True)
class Conditions:
    """What ``--sensor-latency`` and ``--faults`` add to an evaluation run."""

    sensor_latency_s: float = 0.0
    faults: Any = None                     # exca_plant_sim.faults.FaultSchedule or None
    plant: Any = None                      # --plant: exca_plant_sim.corners.PlantSpec or None
    gains: Any = None                      # --gains: a dict of gains fields, or None


def _conditions(args: argparse.Namespace) -> Conditions:
    """Return the run conditions of ``run``, ``compare`` and ``seeds``.

    ValueError names the option.
    """
    import yaml

    from exca_plant_sim.files import load_faults
    latency = args.sensor_latency
    if not (math.isfinite(latency) and 0.0 <= latency <= MAX_SENSOR_LATENCY_S):
        raise ValueError(f'--sensor-latency = {latency!r}: must be within [0, '
                         f'{MAX_SENSOR_LATENCY_S:g}] s')
    faults = None
    if args.faults:
        try:
            faults = load_faults(args.faults)
        except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
            raise ValueError(f'--faults = {args.faults!r}: {exc}') from None
    plant = None
    if getattr(args, 'plant', ''):
        from exca_plant_sim.corners import load_plant
        try:
            plant = load_plant(args.plant)
        except (OSError, ValueError) as exc:
            raise ValueError(f'--plant = {args.plant!r}: {exc}') from None
        if getattr(args, 'commissioned', False):
            raise ValueError('--commissioned: not with --plant (the ramp test runs on the '
                             'evaluation plant, not on a corner plant)')
    gains = opt.parse_gains(getattr(args, 'gains', None)) or None
    if gains:
        from exca_funnel_control.evaluation.campaign import check_gains
        controllers = ([args.controller] if getattr(args, 'controller', None)
                       else opt.parse_controllers(args.controllers))
        check_gains(gains, controllers, bool(getattr(args, 'commissioned', False)))
    return Conditions(latency, faults, plant, gains)


def _check_scenario(name: str) -> None:
    from exca_funnel_control.evaluation.closed_loop import SCENARIOS
    if name not in SCENARIOS:
        raise ValueError(f"--scenario = {name!r}: must be one of {', '.join(SCENARIOS)}")


def _write_metrics_json(path: Path, data: object) -> None:
    """Strict JSON: a non-finite number is written as null, with a warning."""
    from exca_funnel_control.evaluation.report import json_safe, nonfinite_fields
    records = data if isinstance(data, list) else [data]
    for r in records:
        bad = nonfinite_fields(r)
        if bad:
            print(f"warning: {r.get('controller')}: not finite, written as null: "
                  f"{', '.join(bad)}", file=sys.stderr)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(json_safe(data), fh, indent=2, allow_nan=False)
        fh.write('\n')
    print(f'wrote {path}')


@dataclass(frozen=True)
class EvalTask:
    """One closed-loop run of ``run``, ``compare`` or ``seeds``: all a worker needs.

    ``deadband_V``: the deadband measured on the scenario's plant (:func:`_commission`);
    the controller is commissioned with it, and the metrics object carries it as
    ``commissioned_deadband_V``. None: not commissioned. ``conditions``: sensor latency,
    faults and plant (``closed_loop.evaluate``). ``arrays``: return the trace arrays.
    """

    controller: str
    seed: int
    scenario: str
    duration_s: float
    noise: bool
    arrays: bool = True
    deadband_V: float | None = None
    conditions: Conditions = Conditions()


def evaluate_task(task: EvalTask) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Return the metrics object and (if ``task.arrays``) the trace arrays of one run.

    It raises what the run raises (:func:`~exca_funnel_control.evaluation.runner.run_all` makes
    that a failure).
    """
    from exca_funnel_control.evaluation.report import trace_arrays
    c = task.conditions
    record, trace = closed_loop.evaluate(task.controller, task.scenario, task.seed,
                                         task.duration_s, task.noise, deadband_V=task.deadband_V,
                                         sensor_latency_s=c.sensor_latency_s, faults=c.faults,
                                         plant=c.plant, gains_overrides=c.gains)
    if c.gains:
        record['gains_overrides'] = dict(c.gains)
    if task.deadband_V is not None:
        record['commissioned_deadband_V'] = task.deadband_V
    return record, trace_arrays(trace) if task.arrays else None


def _commission(seeds: Sequence[int], noise: bool, command: str) -> dict[int, float] | None:
    """Run the ramp test of ``exca_eval deadband`` on the scenario's plant (``--commissioned``).

    The evaluation plant, empty bucket, once per noise seed; the estimate per seed, or None (after
    a message) if a test did not end with one.
    """
    from exca_funnel_control.evaluation.deadband_id import measured_deadband
    found = {}
    for seed in seeds:
        try:
            found[seed] = measured_deadband(seed=seed, noise=noise)
        except RuntimeError as exc:
            print(f'exca_eval {command}: commissioning (seed {seed}) failed: {exc}',
                  file=sys.stderr)
            return None
        print(f'commissioned: the ramp test measured {found[seed]:.3f} V (seed {seed})',
              flush=True)
    return found


def _cmd_run(args: argparse.Namespace) -> int:
    from exca_funnel_control.evaluation.report import summary_line
    opt.check_controller(args.controller)
    _check_scenario(args.scenario)
    check_duration(args.duration)
    conditions = _conditions(args)
    deadband = None
    if args.commissioned:
        found = _commission([args.seed], not args.no_noise, 'run')
        if found is None:
            return 1
        deadband = found[args.seed]
    task = EvalTask(args.controller, args.seed, args.scenario, args.duration,
                    not args.no_noise, False, deadband, conditions)
    (_, result, failure), = run_all(evaluate_task, [task])
    if result is None:
        print(f'exca_eval run: {args.controller} on {args.scenario} failed: {failure}',
              file=sys.stderr)
        return 1
    record = result[0]
    _write_metrics_json(Path(args.json), record)
    print(summary_line(record))
    return 0


def _out_dir(text: str) -> Path:
    """``--out``: the folder, created; ValueError if it names a file."""
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise ValueError(f'--out = {str(out)!r}: exists and is not a directory')
    out.mkdir(parents=True, exist_ok=True)
    return out


#: tell(controller, seed, metrics object or None, trace arrays or None, failure or None)
Tell = Callable[[str, int, 'dict[str, Any] | None', 'dict[str, Any] | None', 'str | None'], None]


def _run_pairs(pairs: Sequence[tuple[str, int]], scenario: str, duration_s: float,
               noise: bool, jobs: int, arrays: bool, tell: Tell,
               deadbands: Mapping[int, float] | None = None,
               conditions: Conditions = Conditions()) -> None:
    """Run each (controller, seed) pair once on :func:`~.runner.run_all` with ``jobs`` workers.

    ``tell`` hears of each run as it ends. ``deadbands``: the measured deadband per seed
    (:func:`_commission`), None: not commissioned. ``conditions``: sensor latency, faults and plant
    of every run.
    """
    tasks = [EvalTask(name, seed, scenario, duration_s, noise, arrays,
                      None if deadbands is None else deadbands[seed], conditions)
             for name, seed in pairs]
    for task, result, failure in run_all(evaluate_task, tasks, jobs):
        record, trace = result if result is not None else (None, None)
        tell(task.controller, task.seed, record, trace, failure)


def _write_outputs(out: Path, records: list[dict[str, Any]], table: str) -> None:
    """``metrics.json`` and ``table.md`` into ``out``; the table is also printed."""
    _write_metrics_json(out / 'metrics.json', records)
    (out / 'table.md').write_text(table, encoding='utf-8')
    print(f"wrote {out / 'table.md'}")
    print(table)


def _cmd_compare(args: argparse.Namespace) -> int:
    from exca_funnel_control.evaluation.closed_loop import make_scenario
    from exca_funnel_control.evaluation.report import (
        comparison_markdown,
        summary_line,
        write_figures,
    )
    _check_scenario(args.scenario)
    check_duration(args.duration)
    names = parse_controllers(args.controllers)
    jobs = min(opt.jobs(args.jobs), len(names))
    conditions = _conditions(args)
    out = _out_dir(args.out)
    noise = not args.no_noise
    deadbands = _commission([args.seed], noise, 'compare') if args.commissioned else None
    if args.commissioned and deadbands is None:
        return 1
    t0 = time.perf_counter()
    results: dict[str, tuple[dict[str, Any] | None, dict[str, Any] | None, str | None]] = {}

    def tell(name: str, seed: int, record: dict[str, Any] | None,
             arrays: dict[str, Any] | None, failure: str | None) -> None:
        results[name] = (record, arrays, failure)
        if record is not None:
            print(summary_line(record), flush=True)
        else:
            print(f'exca_eval compare: {name} on {args.scenario} failed: {failure}',
                  file=sys.stderr, flush=True)

    _run_pairs([(name, args.seed) for name in names], args.scenario, args.duration, noise,
               jobs, True, tell, deadbands, conditions)
    t_runs = time.perf_counter() - t0

    records = [results[n][0] for n in names if results[n][0] is not None]
    traces = {n: results[n][1] for n in names if results[n][1] is not None}
    failed = [n for n in names if results[n][0] is None]
    if not records:
        print(f"exca_eval compare: every run failed ({', '.join(failed)})", file=sys.stderr)
        return 1
    _write_outputs(out, records, comparison_markdown(records, noise))
    if args.figures:
        steps = make_scenario(args.scenario).torque_steps
        onset = steps[0].t_start_s if steps else None
        for path in write_figures(out, traces, records, args.scenario, step_onset_s=onset):
            print(f'wrote {path}')
    sim_s = args.duration * len(records)
    print(f'compare: {len(records)} runs of {args.duration:g} s in {t_runs:.1f} s wall with '
          f'{jobs} worker(s) ({sim_s / t_runs:.2f} s simulated per wall second), '
          f'{time.perf_counter() - t0:.1f} s in all')
    if failed:
        print(f"exca_eval compare: failed: {', '.join(failed)} (left out of the outputs)",
              file=sys.stderr)
        return 1
    return 0


#: largest number of seeds ``exca_eval seeds`` takes (a typo like 0-10000 would run for hours)
MAX_SEEDS = 1000


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-7"``, ``"1,5,9"`` or a mix (``"0-3,10"``): sorted, each once.

    Raises ValueError naming the option for an empty list, a negative seed, a range that
    runs backwards, more than :data:`MAX_SEEDS` seeds or anything that is not an integer.
    """
    seeds: set[int] = set()
    for part in (p.strip() for p in text.split(',')):
        if not part:
            continue
        lo_txt, sep, hi_txt = part.partition('-')
        try:
            lo = int(lo_txt)
            hi = int(hi_txt) if sep else lo
        except ValueError:
            raise ValueError(f'--seeds = {text!r}: {part!r} is not a seed (N) or a range '
                             '(N-M) of integers >= 0') from None
        if lo < 0 or hi < lo:
            raise ValueError(f'--seeds = {text!r}: {part!r} must be N or N-M with 0 <= N <= M')
        if hi - lo + 1 + len(seeds) > MAX_SEEDS:
            raise ValueError(f'--seeds = {text!r}: more than {MAX_SEEDS} seeds')
        seeds.update(range(lo, hi + 1))
    if not seeds:
        raise ValueError(f'--seeds = {text!r}: no seed given')
    return sorted(seeds)


def _cmd_seeds(args: argparse.Namespace) -> int:
    from exca_funnel_control.evaluation.report import (
        fig_seeds,
        seed_summary_markdown,
        summary_line,
    )
    _check_scenario(args.scenario)
    check_duration(args.duration)
    names = parse_controllers(args.controllers)
    seeds = parse_seeds(args.seeds)
    pairs = [(name, seed) for name in names for seed in seeds]
    jobs = min(opt.jobs(args.jobs), len(pairs))
    conditions = _conditions(args)
    out = _out_dir(args.out)
    noise = not args.no_noise
    deadbands = _commission(seeds, noise, 'seeds') if args.commissioned else None
    if args.commissioned and deadbands is None:
        return 1
    t0 = time.perf_counter()
    results: dict[tuple[str, int], tuple[dict[str, Any] | None, str | None]] = {}

    def tell(name: str, seed: int, record: dict[str, Any] | None, _arrays: object,
             failure: str | None) -> None:
        results[(name, seed)] = (record, failure)
        if record is not None:
            print(f'[{len(results)}/{len(pairs)}] {summary_line(record)}', flush=True)
        else:
            print(f'exca_eval seeds: {name} on {args.scenario}, seed {seed}, failed: {failure}',
                  file=sys.stderr, flush=True)

    _run_pairs(pairs, args.scenario, args.duration, noise, jobs, False, tell, deadbands,
               conditions)
    t_runs = time.perf_counter() - t0
    records = [results[p][0] for p in pairs if results[p][0] is not None]
    failed = [p for p in pairs if results[p][0] is None]
    if not records:
        print('exca_eval seeds: every run failed', file=sys.stderr)
        return 1
    _write_outputs(out, records, seed_summary_markdown(records, noise))
    if args.figures:
        path = fig_seeds(out / 'fig_seeds.png', records, args.scenario)
        if path is not None:
            print(f'wrote {path}')
    print(f'seeds: {len(records)} runs of {args.duration:g} s in {t_runs:.1f} s wall with '
          f'{jobs} worker(s)')
    if failed:
        print('exca_eval seeds: failed: ' + ', '.join(f'{n} seed {sd}' for n, sd in failed)
              + ' (left out of the outputs)', file=sys.stderr)
        return 1
    return 0


def _add_evaluation_options(p: argparse.ArgumentParser) -> None:
    """Add what ``run``, ``compare`` and ``seeds`` share.

    Noise, commissioning, latency, faults and plant.
    """
    opt.add_no_noise(p, 'default: cable-sensor and pressure noise on')
    opt.add_commissioned(p, "the scenario's plant (same seed, empty bucket)",
                         'The metrics object then carries commissioned_deadband_V [V]')
    p.add_argument('--sensor-latency', type=float, default=0.0, metavar='S',
                   help='every sensor sample reaches the controller S seconds after it was '
                   'taken, stamped with its sample time, as over a link (default 0; at '
                   f'most {MAX_SENSOR_LATENCY_S:g} s). The metrics object then carries '
                   'sensor_latency_s')
    p.add_argument('--faults', default='', metavar='FILE',
                   help="inject the faults of a fault file (plant_sim's format: a path, or "
                   "a name under the package's config/ such as faults/clock_offset.yaml; "
                   "docs/faults.md). The node's fail-safe rules are not in this loop: the "
                   "controller gets what the faults leave of the samples, and a NaN sample "
                   "makes the run fail. The metrics object then lists the faults")
    p.add_argument('--plant', default='', metavar='NAME',
                   help='run on a named corner plant of config/plants/corners.yaml (e.g. '
                   'emulator, symmetric_valve, worst_stability) instead of the evaluation '
                   'plant: its deviation, plant effects, sensors, 100 Hz bridge and payload '
                   '(docs/campaign.md); FILE:NAME takes plant NAME of a file of the same '
                   'format. The metrics object then carries the plant')
    opt.add_gains(p, 'The metrics object then carries gains_overrides')


def _add_batch_options(p: argparse.ArgumentParser) -> None:
    """Add what ``compare`` and ``seeds`` add: the output folder, controllers, workers."""
    opt.add_out_dir(p)
    opt.add_controllers(p)
    opt.add_jobs(p)


_METRICS_HELP = ("The metrics object (JSON): controller, scenario, seed, duration_s [s], "
                 "joints.{boom,arm,bucket}.{max_abs_deg, mean_abs_deg, std_deg, rms_deg} "
                 "[deg] of the error true joint angle minus reference over the whole run, "
                 "funnel_breaches [control steps with any |e| >= F1 of C1's funnel], "
                 "valve_travel_V_per_s [summed |change| of the three valve commands per "
                 "second, V/s], max_abs_voltage_V [V], wall_s [s of wall time], "
                 "realtime_factor [simulated s per wall s].")


def _configure_run(p: argparse.ArgumentParser) -> None:
    p.description = ('Run one controller on one scenario in-process (controller at 100 Hz '
                     'against the simulated plant at 1 kHz), write the metrics object as '
                     'JSON and print a one-line summary with the realtime factor. '
                     + _METRICS_HELP)
    p.epilog = opt.example('run --controller C1 --scenario step --json results/step_C1.json')
    opt.add_controller(p, required=True)
    opt.add_scenario(p)
    opt.add_seed(p)
    opt.add_duration(p)
    _add_evaluation_options(p)
    opt.add_json(p)
    p.set_defaults(func=_cmd_run)


def _configure_compare(p: argparse.ArgumentParser) -> None:
    p.description = ("Run each controller on the same scenario, seed and duration (in "
                     "parallel worker processes) and write into DIR: metrics.json (a list of "
                     "metrics objects, one per controller, in --controllers order), table.md "
                     "(the paper's Table 2 layout, also printed) and the PNG figures "
                     "fig4_tracking, fig5_boom_error, fig6_arm_error, fig7_metrics, fig8_nn, "
                     "and for the step scenario fig10_boom_error_step, fig11_arm_error_step "
                     "(docs/results.md). A run that fails is reported and left out; the exit "
                     "status is then 1. " + _METRICS_HELP)
    p.epilog = opt.example('compare --scenario step --out results/step')
    opt.add_scenario(p)
    opt.add_seed(p)
    opt.add_duration(p)
    _add_evaluation_options(p)
    _add_batch_options(p)
    opt.add_figures(p, 'the PNG figures')
    p.set_defaults(func=_cmd_compare)


def _configure_seeds(p: argparse.ArgumentParser) -> None:
    p.description = ("Run each controller on the same scenario once per sensor noise seed "
                     "(in parallel worker processes) and write into DIR: metrics.json (a list "
                     "of metrics objects, controller by controller, seeds in rising order), "
                     "table.md (per joint and controller: the max abs error's best, median "
                     "and worst seed, the mean abs error's median and worst, the breaches; "
                     "then, seed by seed, in how many seeds C1's boom and arm errors are "
                     "below each other controller's; also printed) and fig_seeds.png (each "
                     "seed's max and mean abs error, boom and arm). One seed's maximum can "
                     "hinge on a single event. A run that fails is reported and left out; "
                     "the exit status is then 1. " + _METRICS_HELP)
    p.epilog = opt.example('seeds --scenario nominal --seeds 0-7 --out results/seeds')
    opt.add_scenario(p)
    p.add_argument('--seeds', default='0-7', metavar='LIST',
                   help='sensor noise seeds: N, N-M (inclusive) or a comma-separated mix, '
                   f'at most {MAX_SEEDS} (default 0-7); with --no-noise every seed gives '
                   'the same run')
    opt.add_duration(p)
    _add_evaluation_options(p)
    _add_batch_options(p)
    opt.add_figures(p, 'fig_seeds.png')
    p.set_defaults(func=_cmd_seeds)


# --------------------------------------------------------------------------- deadband

def _cmd_deadband(args: argparse.Namespace) -> int:
    import dataclasses

    from exca_funnel_control.evaluation.deadband_id import (
        estimates_markdown,
        mean_estimate,
        RampSettings,
    )
    from exca_funnel_control.model.params import load_machine
    settings = RampSettings(rate_V_per_s=args.rate, u_limit_V=args.u_limit, hold_s=args.hold,
                            bias_V=args.bias, joints=opt.parse_joints(args.joints))
    configured = load_machine().hydraulics.deadband_V
    if args.ros_args is not None and not args.ros:
        raise ValueError('--ros-args: only with --ros')
    if args.ros:
        if args.plant_deadband is not None:
            raise ValueError('--plant-deadband: only for the simulated bench (without --ros)')
        opt.check_timeouts(args.stale_timeout, args.start_timeout)
        from exca_funnel_control.evaluation.identify import run_on_bus
        print(f'deadband: ramp test over DDS on /joint_states -> /valve_voltages, up to '
              f'{settings.u_limit_V:g} V at {settings.rate_V_per_s:g} V/s', flush=True)
        test = run_on_bus(settings, args.stale_timeout, args.start_timeout,
                          log=lambda m: print(m, flush=True), ros_args=args.ros_args)
        mode = 'ros'
    else:
        from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
        from exca_funnel_control.evaluation.deadband_id import identify_offline
        deviation = PLANT_DEVIATION
        if args.plant_deadband is not None:
            if not (math.isfinite(args.plant_deadband) and 0.0 <= args.plant_deadband < 5.0):
                raise ValueError(f'--plant-deadband = {args.plant_deadband!r}: must be in '
                                 '[0, 5) V')
            deviation = dataclasses.replace(PLANT_DEVIATION, deadband_V=args.plant_deadband)
        print(f'deadband: ramp test on the simulated bench (plant deadband '
              f'{deviation.deadband_V:g} V, seed {args.seed})', flush=True)
        test = identify_offline(settings, deviation, args.seed, not args.no_noise)
        mode = 'offline'
    table = estimates_markdown(test, configured)
    print(table)
    est = test.estimates()
    missing = [k for k, e in est.items() if e['deadband_estimate_V'] is None]
    mean = mean_estimate(test)
    if mean is not None:
        print(f'mean estimate {mean:.3f} V over {len(est) - len(missing)} valve(s); '
              f'the controllers compensate hydraulics.deadband_V = {configured:g} V '
              '(config/excavator.yaml) unless commissioned with the estimate: '
              f'ros2 run exca_funnel_control funnel_controller --ros-args '
              f'-p measured_deadband_V:={max(mean, 0.0):.3f}')
    if args.json:
        opt.write_json(args.json, {
            'mode': mode, 'settings': dataclasses.asdict(settings),
            'configured_deadband_V': configured, 'aborted': test.aborted,
            'ramps': [dataclasses.asdict(r) for r in test.results], 'estimates': est})
    if test.aborted is not None:
        print(f'exca_eval deadband: stopped: {test.aborted}', file=sys.stderr)
        return 1
    if missing:
        print('exca_eval deadband: no breakaway below --u-limit on ' + ', '.join(missing),
              file=sys.stderr)
        return 1
    return 0


def _configure_deadband(p: argparse.ArgumentParser) -> None:
    p.description = ("The ramp test of exca_funnel_control/evaluation/deadband_id.py, one "
                     "valve and direction at a time, the other valves at 0 V: fit the joint's "
                     "drift at 0 V, ramp the voltage until the joint leaves the drift line by "
                     "0.15 deg, take that breakaway voltage [V], rest, next. The estimate is "
                     "the mean of the two directions minus --bias. Without --ros it runs on "
                     "the simulated bench (the evaluation plant); with --ros it commands "
                     "/valve_voltages from /joint_states on this ROS domain and refuses to "
                     "start while another node publishes /valve_voltages. It sends 0 V at "
                     "once on an emergency stop, an invalid or stale joint state, a joint "
                     "moving more than 3 deg, SIGINT or SIGTERM. Exit status 0 when every "
                     "valve was estimated, 1 if the test stopped or a valve did not break "
                     "away below --u-limit, 2 for bad options.")
    p.epilog = opt.example('deadband --json deadband.json',
                        'deadband --ros --json deadband_machine.json')
    opt.add_ramp(p)
    p.add_argument('--rate', type=float, default=0.05, metavar='V_PER_S',
                   help='ramp rate [V/s] (default 0.05)')
    p.add_argument('--bias', type=float, default=0.03, metavar='V',
                   help='over-read of the breakaway voltage subtracted from the estimate [V] '
                   '(default 0.03, measured on the simulator at 0.05 V/s)')
    opt.add_json(p, 'write settings, ramps and estimates as JSON', required=False)
    p.add_argument('--plant-deadband', type=float, default=None, metavar='V',
                   help="simulated bench only: the plant's deadband [V] (default the "
                   "evaluation plant's 0.15 V)")
    opt.add_seed(p, 'simulated bench only: sensor noise seed')
    opt.add_no_noise(p, 'simulated bench only')
    opt.add_ros_bus(p, 'exca_deadband_ramp', 'joint state',
                    ": at 0.05 V/s the ramp rises by 0.0125 V in that time, and the bridge's "
                    "own command timeout still applies")
    p.set_defaults(func=_cmd_deadband)


# --------------------------------------------------------------------------- commission

def _parse_levels(text: str) -> tuple[float, ...]:
    try:
        levels = tuple(float(v) for v in text.split(',') if v.strip())
    except ValueError:
        raise ValueError(f'--levels = {text!r}: comma-separated openings [V]') from None
    return levels


def _cmd_commission(args: argparse.Namespace) -> int:
    import dataclasses

    from exca_funnel_control.evaluation import commission as cm
    from exca_funnel_control.evaluation.deadband_id import RampSettings
    from exca_funnel_control.model.params import load_machine, PlantDeviation
    if args.ros_args is not None and not args.ros:
        raise ValueError('--ros-args: only with --ros')
    if args.ros and (args.plant or args.corners):
        raise ValueError('--plant, --corners: only for the simulated plant (without --ros)')
    machine = load_machine(args.machine_file or None)
    if args.corners:
        from exca_plant_sim.corners import plant_names
        names = plant_names() if args.corners == 'all' else \
            [n.strip() for n in args.corners.split(',') if n.strip()]
        table, rows = cm.corners_table(names, args.seed, machine,
                                       log=lambda m: print(m, flush=True))
        print('largest error per plant over joints and directions (commission.py, '
              f'seed {args.seed}):\n' + table)
        if args.json:
            opt.write_json(args.json, rows)
        return 1 if any('aborted' in r for r in rows.values()) else 0
    joints = opt.parse_joints(args.joints)
    io_delay = args.io_delay
    spec = None
    if not args.ros and args.plant:
        from exca_plant_sim.corners import load_plant
        spec = load_plant(args.plant)
        if io_delay is None:                # a bridge's tick and the sensors' latency
            io_delay = (1.0 / spec.bridge.rate_hz if spec.bridge is not None else 0.0) + \
                spec.sensors.latency_s
    if io_delay is None:
        io_delay = 0.0
    settings = cm.CommissionSettings(
        levels_V=_parse_levels(args.levels), u_limit_V=args.u_limit, pulse_V=args.pulse,
        travel_limit_rad=math.radians(args.travel_limit),
        step_travel_rad=math.radians(args.step_travel), io_delay_s=io_delay, joints=joints,
        ramp=RampSettings(u_limit_V=args.u_limit, hold_s=args.hold, joints=joints))
    truth = None
    if args.truth_deviation:
        try:
            truth_dev = PlantDeviation.from_dict(json.loads(args.truth_deviation))
        except (json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f'--truth-deviation = {args.truth_deviation!r}: {exc}') from None
        truth = cm.plant_truth(truth_dev, machine)
    if args.ros:
        opt.check_timeouts(args.stale_timeout, args.start_timeout)
        from exca_funnel_control.evaluation.identify import run_on_bus
        print('commission: over DDS on joint_states, cylinder_pressures -> valve_voltages '
              f'(ramp, then steps {settings.levels_V} V past the deadband and '
              f'{settings.pulse_V:g} V pulses, at most {settings.u_limit_V:g} V)', flush=True)
        test = run_on_bus(None, args.stale_timeout, args.start_timeout,
                          log=lambda m: print(m, flush=True), ros_args=args.ros_args,
                          test=cm.Commissioning(machine, settings), pressures=True,
                          name='exca_commission', label='commission', max_s=args.max_time)
        mode = 'ros'
    else:
        from exca_funnel_control.evaluation.closed_loop import PLANT_DEVIATION
        what = spec.name if spec is not None else 'the evaluation plant'
        print(f'commission: on the simulated plant ({what}, seed {args.seed})', flush=True)
        test = cm.commission_offline(settings, seed=args.seed, noise=not args.no_noise,
                                     machine=machine, spec=spec)
        if truth is None:
            truth = cm.plant_truth(spec if spec is not None else PLANT_DEVIATION, machine)
        mode = 'offline'
    if test.aborted is not None:
        print(f'exca_eval commission: stopped: {test.aborted}', file=sys.stderr)
        if args.json:
            opt.write_json(args.json, {'mode': mode, 'aborted': test.aborted,
                                    'settings': dataclasses.asdict(settings)})
        return 1
    est = test.estimates()
    summ = cm.summary(est, machine)
    new = cm.commissioned_machine(machine, summ)
    lines = []
    for key in ('valve_gain', 'rod_edge_ratio', 'deadband_V', 'spool_tau_s', 'beta_e_Pa'):
        e = summ[key]
        sd = '' if e['sd'] is None else f" (sd {e['sd']:.3g}, n {e['n']})"
        lines.append(f"  {key}: {e['value']:.4g}{sd}" + ('' if e['measured'] else
                                                          " (not measured: the file's)"))
    for name, pj in summ['per_joint'].items():
        wh = pj['omega_h_rad_s']
        lines.append(f'  {name}: omega_h ' + ('not resolved' if wh is None else
                                              f"{wh:.1f} rad/s, zeta {pj['zeta']:.2f}"))
    print('measured:\n' + '\n'.join(lines))
    header = (f'Machine file written by exca_eval commission ({mode}'
              + (f', plant {spec.name}' if spec is not None else '')
              + f") from {args.machine_file or 'the packaged config/excavator.yaml'}:\n"
              "hydraulics.valve_gain, rod_edge_ratio, deadband_V, spool_tau_s and "
              "beta_e_Pa are measured\n(per joint and direction in the JSON report); "
              "everything else is the input file's.")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(cm.machine_yaml(new, header), encoding='utf-8')
    load_machine(args.out)                      # it loads as the node will load it
    print(f'wrote {args.out}; start the controller with it, and with the deadband as '
          'measured (which selects the gains for a measured deadband): ros2 run '
          f'exca_funnel_control funnel_controller --ros-args -p machine_file:={args.out} '
          f'-p measured_deadband_V:={new.hydraulics.deadband_V:.3f}')
    rep = cm.report(test, est, summ, truth)
    rep['mode'] = mode
    if truth is not None:
        print(cm.accuracy_markdown(rep['accuracy']))
    if args.json:
        opt.write_json(args.json, rep)
    missing = [k for k in ('valve_gain', 'spool_tau_s', 'beta_e_Pa') if not summ[k]['measured']]
    if missing:
        print('exca_eval commission: not measured: ' + ', '.join(missing), file=sys.stderr)
        return 1
    return 0


def _configure_commission(p: argparse.ArgumentParser) -> None:
    p.description = ("exca_funnel_control/evaluation/commission.py (docs/commissioning.md): "
                     "the deadband ramp test, then per joint two constant-voltage steps each "
                     "way (--levels V past the deadband, each until the joint has moved "
                     "--step-travel deg or for 1.5 s) and a short pulse each way, with 0 V "
                     "between them. From the strokes and the chamber pressures: each "
                     "direction's valve flow gain and deadband, the rod edge ratio, the spool "
                     "lag, the hydraulic natural frequency and the bulk modulus. Writes "
                     "--out, a machine file for funnel_controller's machine_file, and --json, "
                     "the report with every estimate, its scatter and the raw samples. With "
                     "--ros it runs over DDS (joint_states, cylinder_pressures in, "
                     "valve_voltages out, emergency_stop obeyed); without it on the simulated "
                     "plant. 0 V at once on an emergency stop, stale or invalid input, "
                     "another valve_voltages publisher, a joint moving more than "
                     "--travel-limit deg, SIGINT or SIGTERM. Exit status 0 when everything "
                     "was measured, 1 if the test stopped or a value was not measured, 2 for "
                     "bad options.")
    p.epilog = opt.example('commission --out commissioned_machine.yaml --json commission.json',
                        'commission --corners all --json corners.json')
    p.add_argument('--out', default='commissioned_machine.yaml', metavar='PATH',
                   help='machine file to write (default commissioned_machine.yaml)')
    opt.add_json(p, 'write the report as JSON', required=False)
    p.add_argument('--machine-file', default='', metavar='PATH',
                   help='the machine file whose geometry, areas, volumes and supply the test '
                   'uses and whose other values it keeps (default the packaged one)')
    opt.add_ramp(p, 'largest voltage applied, ramp, steps and pulses')
    p.add_argument('--levels', default='0.1,0.2', metavar='LIST',
                   help='step openings past the measured deadband [V] (default 0.1,0.2)')
    p.add_argument('--pulse', type=float, default=1.0, metavar='V',
                   help='voltage of the 40 ms pulses that ring the oil [V] (default 1.0)')
    p.add_argument('--travel-limit', type=float, default=8.0, metavar='DEG',
                   help='stop when a joint leaves its position at the start of its steps by '
                   'more [deg] (default 8)')
    p.add_argument('--step-travel', type=float, default=3.0, metavar='DEG',
                   help='a step ends when its joint has moved this far [deg] (default 3)')
    p.add_argument('--io-delay', type=float, default=None, metavar='S',
                   help="the bridge's command delay, taken off the measured lag [s] (default "
                   "0; with --plant the corner plant's bridge tick plus its sensor latency; "
                   "plant_sim: one sensor period, 0.005)")
    p.add_argument('--truth-deviation', default='', metavar='JSON',
                   help="the plant's PlantDeviation as JSON (e.g. plant_sim's deviation "
                   "parameters) to print and store the accuracy against it; the simulated "
                   "plant's is known")
    p.add_argument('--plant', default='', metavar='NAME',
                   help='simulated only: a corner plant of config/plants/corners.yaml '
                   '(default the evaluation plant)')
    p.add_argument('--corners', default='', metavar='LIST',
                   help='simulated only: commission each corner plant (a comma-separated '
                   'list, or all) and print the accuracy table of docs/commissioning.md '
                   '(--json: the rows); no machine file is written')
    opt.add_seed(p, 'simulated only: sensor noise seed')
    opt.add_no_noise(p, 'simulated only')
    p.add_argument('--max-time', type=float, default=900.0, metavar='S',
                   help='--ros only: stop the whole test after S wall seconds (default 900)')
    opt.add_ros_bus(p, 'exca_commission', 'joint state or pressures')
    p.set_defaults(func=_cmd_commission)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f'exca_eval {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
