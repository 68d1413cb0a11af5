# SPDX-License-Identifier: Apache-2.0
"""Independent runs of one function: in this process, on a local process pool or on Dask.

:func:`run_all` runs ``fn(task)`` for every task and yields an :class:`Outcome` as each run
ends, in the order runs finish. ``exca_eval compare``, ``seeds`` and ``campaign`` use it.

Where: with a Dask ``client`` (``dask.distributed.Client``) on its cluster, whose workers
need this package installed; else, for ``jobs`` > 1 and more than one task, on a local
pool of ``min(jobs, tasks)`` worker processes (``spawn``, not ``fork``: the parent may
hold threads, of a test session, rclpy or tqdm's monitor, that a forked child would
inherit in an undefined state); else in this process. ``fn`` and the tasks must pickle
for a pool or a cluster (a module-level function, plain data).

One failure rule: a run that raises, or whose worker dies (``BrokenProcessPool``, Dask's
``KilledWorker``), is an outcome with ``result`` None and ``failure`` the text
``"ExceptionType: message"`` (text, because some exceptions, ``FunnelBreach``, do not
survive pickling back to the parent); the other runs go on. Only KeyboardInterrupt and
SystemExit stop :func:`run_all`: queued runs are then dropped and the running ones (at
most ``jobs``) finish, or, on Dask, are cancelled.
"""
from __future__ import annotations

import functools
import os
from typing import Any, Callable, Iterator, NamedTuple, Sequence, TypeVar

T = TypeVar('T')
R = TypeVar('R')


class Outcome(NamedTuple):
    """One ended run: its task, its result (None if it failed) and why it failed (or None)."""

    task: Any
    result: Any
    failure: str | None


def usable_cores() -> int:
    """Return the cores this process may run on: the default of every ``--jobs``."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def describe(exc: BaseException) -> str:
    """``"ExceptionType: message"``, the failure text of a run."""
    return f'{type(exc).__name__}: {exc}'


def _guarded(fn: Callable[[T], R], task: T) -> tuple[R | None, str | None]:
    """``(fn(task), None)``, or ``(None, failure text)`` if it raised (in the worker)."""
    try:
        return fn(task), None
    except Exception as exc:  # noqa: BLE001 - the failure rule of the module docstring
        return None, describe(exc)


def run_all(fn: Callable[[T], R], tasks: Sequence[T], jobs: int = 1,
            client: Any = None) -> Iterator[Outcome]:
    """Run ``fn(task)`` for each of ``tasks``.

    An :class:`Outcome` as each ends (module docstring: where they run, and the failure rule).
    """
    guarded = functools.partial(_guarded, fn)
    if client is not None:
        yield from _on_dask(guarded, tasks, client)
    elif jobs > 1 and len(tasks) > 1:
        yield from _on_pool(guarded, tasks, min(jobs, len(tasks)))
    else:
        for task in tasks:
            yield Outcome(task, *guarded(task))


def _on_pool(guarded: Callable[[T], tuple[Any, str | None]], tasks: Sequence[T],
             jobs: int) -> Iterator[Outcome]:
    from concurrent.futures import as_completed, ProcessPoolExecutor
    import multiprocessing

    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context('spawn'))
    try:
        futures = {pool.submit(guarded, t): t for t in tasks}
        for fut in as_completed(futures):
            try:
                yield Outcome(futures[fut], *fut.result())
            except Exception as exc:  # noqa: BLE001 - the worker died (BrokenProcessPool)
                yield Outcome(futures[fut], None, describe(exc))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _on_dask(guarded: Callable[[T], tuple[Any, str | None]], tasks: Sequence[T],
             client: Any) -> Iterator[Outcome]:
    from dask.distributed import as_completed

    # pure=False: a fresh key per run, so two studies on one cluster never share results
    futures = client.map(guarded, list(tasks), pure=False)
    task_of = {f.key: t for f, t in zip(futures, tasks)}
    try:
        for fut in as_completed(futures):
            task = task_of[fut.key]
            try:
                yield Outcome(task, *fut.result())
            except Exception as exc:  # noqa: BLE001 - a lost worker (KilledWorker)
                yield Outcome(task, None, describe(exc))
            fut.release()
    finally:
        client.cancel(futures)    # on Ctrl-C: nothing left running for nobody


def connect(address: str) -> Any:
    """Return a ``dask.distributed.Client`` of the scheduler at ``address`` (else ValueError)."""
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - installed with the project
        raise ValueError(f'--scheduler needs dask.distributed: {exc}') from exc
    try:
        return Client(address, timeout='20s')
    except (OSError, TimeoutError, ValueError) as exc:
        raise ValueError(f'--scheduler = {address!r}: cannot connect: {exc}') from exc
