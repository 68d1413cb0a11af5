# SPDX-License-Identifier: Apache-2.0
"""The controller node's sensor-to-command latency on rclpy's two single-threaded executors.

    python scripts/executor_latency.py --rounds 3 --seconds 10 --json out/executors.json

Measures, in interleaved rounds, ``exca_eval bench``'s DDS latency (C1, the bench's
199.8 Hz sample feed; docs/benchmarks.md defines every figure) of a ``funnel_controller``
subprocess spun two ways, with ``trigger: samples`` (the step runs on the samples'
arrival, so the executor's wake-up is in the figure) and ``trigger: timer``:

* ``single``: the executable as shipped (``run_node``: rclpy's Python
  ``SingleThreadedExecutor`` without the safety callback group, which a thread of its
  own spins: docs/ros_interface.md, "Threads");
* ``events``: every callback of the node on rclpy's ``EventsExecutor``
  (``rclpy.experimental``, in C++), and no safety thread, because that executor takes
  whole nodes: it cannot leave one callback group to another thread. An e-stop then
  waits behind whatever callback runs.

Prints per executor and trigger the median over the rounds of each figure's p50 and p99,
and the runs that failed (the controller latched a fault, or did not start) with why.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import signal
import statistics
import sys
from typing import Any

FIGURES = ('dds_latency_ms', 'sample_age_at_tick_ms', 'tick_to_publish_ms', 'period_jitter_ms')
EXECUTORS = ('single', 'events')


def serve(executor: str, ros_args: list[str]) -> int:
    """Run the controller node on ``executor`` until SIGINT/SIGTERM (the subprocess)."""
    from exca_funnel_control.ros import controller_node
    if executor == 'single':
        return controller_node.main(ros_args)
    import rclpy
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context)     # rclpy's handlers: a signal shuts down
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown(context=context))
    node = controller_node.FunnelControllerNode(context=context, freeze_gc=True)
    ex = EventsExecutor(context=context)
    ex.add_node(node)
    try:
        while context.ok():                # as run_node spins (its bounded wait)
            ex.spin_once(timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


def measure(rounds: int, seconds: float) -> dict[str, Any]:
    from exca_funnel_control.evaluation.bench import dds_latency
    runs: dict[str, list[dict[str, Any]]] = {}
    failures: dict[str, list[str]] = {}
    for r in range(rounds):
        for trigger in ('samples', 'timer'):
            for executor in EXECUTORS:
                key = f'{executor}/{trigger}'
                try:
                    d = dds_latency(seconds, 'C1', trigger=trigger,
                                    node_command=[sys.executable, __file__, '--serve', executor])
                except RuntimeError as exc:       # the controller faulted or did not start
                    failures.setdefault(key, []).append(str(exc))
                    print(f'round {r + 1}: {executor:6s} trigger {trigger:7s} FAILED: {exc}',
                          flush=True)
                    continue
                runs.setdefault(key, []).append({k: d[k] for k in FIGURES})
                lat = d['dds_latency_ms']
                print(f"round {r + 1}: {executor:6s} trigger {trigger:7s} latency p50 "
                      f"{lat['p50']:.2f} p99 {lat['p99']:.2f} ms", flush=True)
    summary = {key: {fig: {q: round(statistics.median(run[fig][q] for run in rs), 3)
                           for q in ('p50', 'p99')} for fig in FIGURES}
               for key, rs in runs.items()}
    return {'rounds': rounds, 'seconds': seconds, 'median_of_rounds': summary, 'runs': runs,
            'failures': failures}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['--serve']:
        return serve(argv[1], argv[2:])
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--rounds', type=int, default=3)
    p.add_argument('--seconds', type=float, default=10.0, help='each measurement (s)')
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args(argv)
    result = measure(args.rounds, args.seconds)
    print(f'median of the completed rounds (of {args.rounds}), p50 / p99 (ms):')
    for key, figs in result['median_of_rounds'].items():
        cells = '  '.join(f"{fig.removesuffix('_ms')} {v['p50']:.2f} / {v['p99']:.2f}"
                          for fig, v in figs.items())
        done = len(result['runs'][key])
        print(f'  {key:15s} ({done} runs) {cells}')
    for key, why in result['failures'].items():
        print(f'  {key:15s} {len(why)} run(s) failed: {why[0]}')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + '\n', encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
