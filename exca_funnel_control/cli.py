"""``exca_eval``: offline studies of the plant and the controllers.

Subcommands:

* ``open-loop``: the plant alone under constant valve voltages.

Every subcommand documents its options and units in ``--help``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np


def _write_json(path: str, data: object) -> None:
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w", encoding="utf-8") as fh:
        json.dump(data, fh)
    print(f"wrote {p}")


def _cmd_open_loop(args: argparse.Namespace) -> int:
    from exca_plant_sim.openloop import run_open_loop
    data = run_open_loop(np.array(args.q0), np.array(args.volts), args.duration, seed=args.seed,
                         noise=not args.no_noise)
    _write_json(args.json, data)
    q_end = np.degrees(np.array(data["q"][-1]))
    print(f"t = {data['t'][-1]:.3f} s: q = [{q_end[0]:.3f}, {q_end[1]:.3f}, {q_end[2]:.3f}] deg")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exca_eval", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("open-loop", help="run the plant alone under constant valve voltages",
                       description="Start the simulated plant at rest (hydrostatic equilibrium, "
                       "valves centred) at pose q0, apply constant valve voltages from t = 0 and "
                       "write the response sampled at the sensor rate (200 Hz) as JSON with keys "
                       "t [s], q [rad], qd [rad/s], q_measured [rad], pressures_Pa [Pa: boom cap, "
                       "boom rod, arm cap, arm rod, bucket cap, bucket rod], volts [V]. Values are "
                       "true plant values unless the key says measured.")
    p.add_argument("--q0", nargs=3, type=float, required=True, metavar=("Q1", "Q2", "Q3"),
                   help="initial joint angles boom, arm, bucket [rad]")
    p.add_argument("--volts", nargs=3, type=float, required=True, metavar=("U1", "U2", "U3"),
                   help="valve voltages boom, arm, bucket [V], limited to +-10 V")
    p.add_argument("--duration", type=float, required=True, metavar="S", help="duration [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    p.add_argument("--json", required=True, metavar="PATH", help="output JSON file")
    p.set_defaults(func=_cmd_open_loop)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


#: later modules add subcommands here (run, compare, bench, campaign)
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"exca_eval {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
