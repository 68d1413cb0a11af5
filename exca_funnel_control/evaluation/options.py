# SPDX-License-Identifier: Apache-2.0
"""The options several ``exca_eval`` subcommands share: declared here once, with their checks.

Each ``add_*`` function adds one option (or one group that always goes together) to a
subcommand's parser; a subcommand passes only what differs (a default, what ``--out``
holds, on which plant ``--commissioned`` runs its ramp test). The ``check_*`` and
``parse_*`` functions raise ValueError naming the option, which ``exca_eval`` turns into
exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any


def check_duration(duration_s: float) -> None:
    """Raise ValueError unless ``--duration`` is a finite number of seconds > 0."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f'--duration = {duration_s!r}: must be a finite number of seconds > 0')


def parse_controllers(text: str) -> list[str]:
    """Return the names of a ``--controllers`` list (``C1,C3``).

    ValueError for an unknown or repeated one.
    """
    from exca_funnel_control.control.factory import CONTROLLERS
    names = [c.strip() for c in text.split(',') if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if not names or bad:
        raise ValueError(f'--controllers = {text!r}: '
                         f"{'unknown ' + ', '.join(bad) if bad else 'empty'}"
                         f"; give a comma-separated list of {', '.join(CONTROLLERS)}")
    if len(set(names)) != len(names):
        raise ValueError(f'--controllers = {text!r}: a controller is listed twice')
    return names


def check_controller(name: str, option: str = '--controller') -> None:
    """Raise ValueError naming ``option`` unless ``name`` is a controller."""
    from exca_funnel_control.control.factory import CONTROLLERS
    if name not in CONTROLLERS:
        raise ValueError(f"{option} = {name!r}: must be one of {', '.join(CONTROLLERS)}")


def jobs(value: int | None) -> int:
    """``--jobs``: the number given (ValueError below 1), or the usable cores for None."""
    from exca_funnel_control.evaluation.runner import usable_cores
    if value is None:
        return usable_cores()
    if value < 1:
        raise ValueError(f'--jobs = {value}: must be >= 1')
    return value


def parse_joints(text: str) -> tuple[int, ...]:
    """``--joints`` (``boom,arm``): the valve indices, in the order given."""
    from exca_funnel_control.safety.monitor import VALVE_NAMES
    names = [n.strip() for n in text.split(',') if n.strip()]
    bad = [n for n in names if n not in VALVE_NAMES]
    if not names or bad or len(set(names)) != len(names):
        raise ValueError(f"--joints = {text!r}: a comma-separated list of "
                         f"{', '.join(VALVE_NAMES)}, each at most once")
    return tuple(VALVE_NAMES.index(n) for n in names)


def check_timeouts(stale_s: float, start_s: float) -> None:
    """``--stale-timeout`` and ``--start-timeout``: each a finite number of seconds > 0."""
    for name, v in (('stale-timeout', stale_s), ('start-timeout', start_s)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f'--{name} = {v!r}: must be > 0 s')


def write_json(path: str | Path, data: object) -> None:
    """``--json PATH``: ``data`` as JSON (parent folders created), and say so."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, 'w', encoding='utf-8') as fh:
        json.dump(data, fh)
    print(f'wrote {p}')


def example(*commands: str) -> str:
    """Return a subcommand's epilog, the last thing its ``--help`` shows.

    Example commands, as typed (``example("run --controller C1 ...")``).
    """
    return 'example:\n' + '\n'.join(f'  exca_eval {c}' for c in commands)


# --------------------------------------------------------------------------- builders

def add_seed(p: argparse.ArgumentParser, what: str = 'seed of the sensor noise') -> None:
    p.add_argument('--seed', type=int, default=0, metavar='N', help=f'{what} (default 0)')


def add_no_noise(p: argparse.ArgumentParser, note: str = '') -> None:
    p.add_argument('--no-noise', action='store_true',
                   help='noise-free sensors' + (f' ({note})' if note else ''))


def add_duration(p: argparse.ArgumentParser, default: float | None = 20.0,
                 note: str = 'two leveling passes out and back', required: bool = False) -> None:
    """``--duration S`` [s] of simulated time."""
    if required:
        p.add_argument('--duration', type=float, required=True, metavar='S',
                       help='simulated duration [s]')
        return
    tail = f'default {default:g} s' + (f': {note}' if note else '') if default is not None \
        else note
    p.add_argument('--duration', type=float, default=default, metavar='S',
                   help=f'simulated duration of each run [s] ({tail})')


def add_controller(p: argparse.ArgumentParser, required: bool = False,
                   option: str = '--controller', what: str = 'controller') -> None:
    """One controller by name (checked by :func:`check_controller`)."""
    from exca_funnel_control.control.factory import CONTROLLERS
    p.add_argument(option, required=required, default=None if required else 'C1',
                   metavar='NAME',
                   help=f"{what}: {', '.join(CONTROLLERS)} (C1 the paper's adaptive funnel "
                   "controller, C2 constant funnels, C3 no funnel, PID the baseline"
                   + ('' if required else '; default C1') + ')')


def add_controllers(p: argparse.ArgumentParser) -> None:
    """Add ``--controllers LIST`` (:func:`parse_controllers`)."""
    from exca_funnel_control.control.factory import CONTROLLERS
    p.add_argument('--controllers', default=','.join(CONTROLLERS), metavar='LIST',
                   help=f"comma-separated controllers to run (default {','.join(CONTROLLERS)})")


def add_scenario(p: argparse.ArgumentParser, required: bool = True, note: str = '') -> None:
    """``--scenario NAME``: one of the shipped scenario files (closed_loop.SCENARIOS)."""
    from exca_funnel_control.evaluation.closed_loop import SCENARIOS
    p.add_argument('--scenario', required=required, default=None if required else 'nominal',
                   metavar='NAME',
                   help=f"evaluation scenario, a file config/scenarios/NAME.yaml: "
                   f"{', '.join(SCENARIOS)}. nominal = repeated leveling passes on a plant that "
                   "deviates from the controller's model; step = plus a step disturbance "
                   "torque from t = 3 s; sandbag = plus two 30 kg payloads"
                   + (f'; {note}' if note else '') + ('' if required else ' (default nominal)'))


def add_jobs(p: argparse.ArgumentParser, note: str = '') -> None:
    """``--jobs N`` (:func:`jobs`): one rule for every subcommand."""
    p.add_argument('--jobs', type=int, default=None, metavar='N',
                   help='worker processes, one run each at a time (default: the usable '
                   'cores, at most one per run; 1 runs everything in this process)'
                   + (f'; {note}' if note else ''))


def add_out_dir(p: argparse.ArgumentParser, holds: str = '', required: bool = True,
                default: str | None = None) -> None:
    p.add_argument('--out', required=required, default=default, metavar='DIR',
                   help='output folder (created; files of the same name are overwritten)'
                   if not holds else f'output folder (created); {holds}')


def add_json(p: argparse.ArgumentParser, what: str = 'output JSON file',
             required: bool = True) -> None:
    p.add_argument('--json', required=required, metavar='PATH',
                   help=what + (' (parent folders are created)' if required else ''))


def add_commissioned(p: argparse.ArgumentParser, where: str, then: str = '') -> None:
    """Add ``--commissioned``: the ramp test of ``exca_eval deadband`` on ``where``.

    The controller then compensates its estimate with the gains for a measured deadband.
    """
    p.add_argument('--commissioned', action='store_true',
                   help="commission first, as on a machine: run the ramp test of 'exca_eval "
                   f"deadband' on {where}, and let the controllers compensate the deadband "
                   "it measured [V], C1/C2/C3 with the gains that go with a measured "
                   "deadband (control.factory.COMMISSIONED_GAINS)"
                   + (f'. {then}' if then else '')
                   + '. Default: the configured deadband (0.1 V, config/excavator.yaml)')


def add_ros_bus(p: argparse.ArgumentParser, node: str, stale_what: str,
                stale_note: str = '') -> None:
    """``--ros``, ``--stale-timeout``, ``--start-timeout`` and ``--ros-args``.

    A test that runs on the machine (or plant_sim) over DDS instead of the simulator.
    """
    p.add_argument('--ros', action='store_true',
                   help='run on the machine (or plant_sim) over DDS instead of the simulator')
    p.add_argument('--stale-timeout', type=float, default=0.25, metavar='S',
                   help=f'--ros only: stop when no valid {stale_what} came for S [s] '
                   f'(default 0.25{stale_note})')
    p.add_argument('--start-timeout', type=float, default=10.0, metavar='S',
                   help='--ros only: give up when no joint state came within S [s] (default 10)')
    p.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=None,
                   metavar='ARG', help=f"--ros only, and last: ROS arguments for the tool's "
                   f"node ({node}), e.g. --ros-args -r __ns:=/bench "
                   "-r emergency_stop:=/operator/estop; its topics are the relative "
                   "joint_states, cylinder_pressures, emergency_stop and valve_voltages")


def add_ramp(p: argparse.ArgumentParser, what: str = 'largest voltage applied') -> None:
    """``--joints``, ``--u-limit`` and ``--hold`` of the deadband ramp test."""
    p.add_argument('--joints', default='boom,arm,bucket', metavar='LIST',
                   help='joints to test, in this order (default boom,arm,bucket)')
    p.add_argument('--u-limit', type=float, default=1.0, metavar='V',
                   help=f'{what} [V] (default 1.0)')
    p.add_argument('--hold', type=float, default=2.0, metavar='S',
                   help='ramp test: 0 V time over which the drift is fitted [s] (default 2)')


def parse_gains(text: str | None) -> dict[str, Any]:
    """``--gains``: a JSON object of gains fields; ValueError naming the option."""
    if not text:
        return {}
    try:
        gains = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f'--gains = {text!r}: not JSON ({exc})') from None
    if not isinstance(gains, dict):
        raise ValueError(f'--gains = {text!r}: must be a JSON object of gains fields')
    return gains


def add_gains(p: argparse.ArgumentParser, then: str) -> None:
    """``--gains JSON``: gains fields set over the controllers' defaults."""
    p.add_argument('--gains', default=None, metavar='JSON',
                   help="gains fields set over every listed controller's defaults, as a "
                   "JSON object, e.g. '{\"nn_mode\": \"full\"}' or '{\"k1\": [0.66, 0.48, "
                   "0.4]}' (fields, units and ranges: config/funnel_controller.yaml; "
                   "refused at start if a controller does not take one). " + then)


def add_figures(p: argparse.ArgumentParser, what: str) -> None:
    """``--figures / --no-figures``: write the PNG figures (default) or not."""
    p.add_argument('--figures', action=argparse.BooleanOptionalAction, default=True,
                   help=f'write {what} (default: yes; --no-figures for the metrics and '
                   'tables only)')
