# SPDX-License-Identifier: Apache-2.0
"""How a campaign's wall time grows with its plants and its run length, locally and on Dask.

    python scripts/campaign_scale.py --plants 20 40 --durations 10 20 --json out/scale.json
    python scripts/campaign_scale.py --plants 40 --durations 20 --dask-workers 2

Each cell runs ``exca_eval campaign --controllers C1 --no-figures`` (the test set of the
wide envelope, a fresh output folder) and times it from the command's start to its end,
the start-up of the pool's worker processes included. Without ``--dask-workers`` the
campaign runs on the local process pool (``--jobs``); with it, on a local Dask cluster of
that many single-threaded worker processes, started here with the ``dask`` command line
(``dask scheduler``, ``dask worker``) on loopback and stopped at the end, through
``--scheduler``: the route a lab takes with a cluster of its own (docs/campaign.md).

Prints one line per cell (plants, run length, wall s, plants per minute, s per run and
worker) and writes them as JSON with ``--json``.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import socket
import subprocess
import sys
import tempfile
import time

from exca_funnel_control.evaluation import runner

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


class LocalDask:
    """A Dask scheduler and ``workers`` worker processes on loopback, from the ``dask`` CLI."""

    def __init__(self, workers: int, log_dir: Path) -> None:
        self.address = f'tcp://127.0.0.1:{_free_port()}'
        self._log_dir = log_dir
        self._procs: list[subprocess.Popen] = []
        self._logs = []
        dask = str(Path(sys.executable).with_name('dask'))
        port = self.address.rsplit(':', 1)[1]
        self._start('scheduler', [dask, 'scheduler', '--host', '127.0.0.1', '--port', port,
                                  '--no-dashboard'])
        for i in range(workers):
            self._start(f'worker{i}', [dask, 'worker', self.address, '--nworkers', '1',
                                       '--nthreads', '1', '--no-dashboard',
                                       '--local-directory', str(log_dir / f'worker{i}')])
        try:      # the campaign's own connect: it retries until the scheduler listens (20 s)
            with runner.connect(self.address) as client:
                client.wait_for_workers(workers, timeout=60.0)
        except BaseException:
            self.stop()                  # nothing left running when the cluster cannot start
            raise

    def _start(self, name: str, argv: list[str]) -> None:
        log = open(self._log_dir / f'{name}.log', 'w', encoding='utf-8')
        self._logs.append(log)
        self._procs.append(subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT))

    def stop(self) -> None:
        for proc in reversed(self._procs):
            proc.terminate()
        for proc in reversed(self._procs):
            try:
                proc.wait(15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for log in self._logs:
            log.close()


def run_cell(plants: int, duration_s: float, jobs: int, scheduler: str | None,
             out: Path) -> dict:
    argv = [sys.executable, '-m', 'exca_funnel_control.evaluation.cli', 'campaign',
            '--plants', str(plants), '--duration', str(duration_s), '--controllers', 'C1',
            '--no-figures', '--no-progress', '--out', str(out)]
    argv += ['--scheduler', scheduler] if scheduler else ['--jobs', str(jobs)]
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):       # 1: a run failed, recorded in results.jsonl
        raise RuntimeError(f'campaign exited with {proc.returncode}:\n{proc.stderr[-2000:]}')
    runs = [json.loads(line) for line in (out / 'results.jsonl').read_text().splitlines()]
    return {'plants': plants, 'duration_s': duration_s, 'wall_s': round(wall, 1),
            'plants_per_min': round(60.0 * plants / wall, 1),
            'run_wall_s_mean': round(sum(r['wall_s'] for r in runs) / len(runs), 3),
            'runs': len(runs), 'failed_runs': sum(r['error'] is not None for r in runs)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--plants', type=int, nargs='+', default=[20, 40])
    p.add_argument('--durations', type=float, nargs='+', default=[10.0, 20.0], metavar='S')
    p.add_argument('--jobs', type=int, default=len(os.sched_getaffinity(0)),
                   help='local pool size (default: the usable cores)')
    p.add_argument('--dask-workers', type=int, default=0, metavar='N',
                   help='run on a local Dask cluster of N worker processes instead')
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='exca_scale_'))
    cluster = LocalDask(args.dask_workers, tmp) if args.dask_workers else None
    where = (f'Dask, {args.dask_workers} workers at {cluster.address}' if cluster
             else f'local pool, {args.jobs} jobs')
    rows = []
    try:
        for plants in args.plants:
            for duration in args.durations:
                row = run_cell(plants, duration, args.jobs, cluster and cluster.address,
                               tmp / f'p{plants}_d{duration:g}')
                row['where'] = where
                rows.append(row)
                print(f"{where}: {plants} plants x {duration:g} s: {row['wall_s']} s wall, "
                      f"{row['plants_per_min']} plants/min, {row['run_wall_s_mean']} s a run "
                      f"({row['failed_runs']} failed)", flush=True)
    finally:
        if cluster is not None:
            cluster.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'cells': rows}, indent=1) + '\n', encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
