# SPDX-License-Identifier: Apache-2.0
"""Shared pytest fixtures; also isolates ROS 2 for the whole test session.

The environment is set at import time, before any test module imports
rclpy (which reads it when the first context is initialised): DDS discovery
stays on loopback, the session has its own domain id and log folder, so two
test runs on one machine do not see each other's nodes. rclpy itself is
imported only inside the fixture: core tests run with rclpy unimportable.
"""

from __future__ import annotations

import atexit
from collections.abc import Iterator
import itertools
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any

import pytest

_DOMAIN_COUNT = 101  # usable ids 1..101 (0 is everybody's default)

# pytest-xdist's workers (scripts/test.sh runs one per core) share the environment, and so its
# ROS_DOMAIN_ID: each takes its own residue class of the ids after it, so that no two
# workers' nodes, in-process or in subprocesses, ever share a domain
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:])
_WORKERS = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_BASE_DOMAIN_ID = int(os.environ.get('ROS_DOMAIN_ID', str(os.getpid() % _DOMAIN_COUNT + 1)))
os.environ['ROS_DOMAIN_ID'] = str((_BASE_DOMAIN_ID - 1 + _WORKER) % _DOMAIN_COUNT + 1)
os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='exca_ros_log_')
atexit.register(shutil.rmtree, os.environ['ROS_LOG_DIR'], ignore_errors=True)

SESSION_DOMAIN_ID = int(os.environ['ROS_DOMAIN_ID'])
_calls = itertools.count()


def _fresh_domain_id() -> int:
    """Return a domain id in 1..101 that no other worker's session or test uses.

    Counted from the first worker's session id, ids ``0 .. workers - 1`` are the
    workers' sessions; worker ``w`` cycles through the ids ``w + workers * k``
    (``k >= 1``) after them.
    """
    per_worker = (_DOMAIN_COUNT - 1 - _WORKER) // _WORKERS     # k = 1 .. per_worker
    offset = _WORKER + _WORKERS * (next(_calls) % per_worker + 1)
    return (_BASE_DOMAIN_ID - 1 + offset) % _DOMAIN_COUNT + 1


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        '--phase', choices=('all', 'parallel', 'serial'), default='all',
        help="run only the tests marked serial ('serial'), only the others ('parallel', "
             "which scripts/test.sh runs on pytest-xdist's workers) or all (default)")


_NODE_TESTS = Path(__file__).resolve().parent / 'node'


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Give every test of test/node one rerun; leave out the other phase's tests (``--phase``).

    The node tests wait for DDS deliveries inside their process with short quiet windows
    (the harness's ``settle``: 20 ms without a message), which a loaded machine can
    stretch past; a failed one runs once more (pytest-rerunfailures, ``flaky``), and one
    that fails twice fails. The left-out tests show as deselected.
    """
    for item in items:
        if _NODE_TESTS in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.flaky(reruns=1))
    phase = config.getoption('--phase')
    if phase == 'all':
        return
    keep, drop = [], []
    for item in items:
        serial = item.get_closest_marker('serial') is not None
        (keep if serial == (phase == 'serial') else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """Yield a private, initialised ``rclpy.Context``; shut it down afterwards.

    Nodes made in a test must pass ``context=ros_context`` and be destroyed by
    the test (``try / finally``). Jazzy's ``rclpy.init`` returns None, so no
    ``with``.
    """
    from exca_funnel_control.testing import private_context
    with private_context() as context:
        yield context


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Return a copy of os.environ for a subprocess, with its own ROS_DOMAIN_ID.

    The domain differs from this session's and from every other ``ros_env``
    of the session, so nodes started in subprocesses meet only each other.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(_fresh_domain_id())
    return env


@pytest.fixture(scope='session', autouse=True)
def compiled_kernels() -> None:
    """Compile (or load) the plant's and the controllers' numba kernels once, first.

    On a fresh checkout the first compile takes 10-40 s on a loaded 2-core machine; paid
    here, it lands in numba's cache in the source tree, so no node a test starts (in this
    process or a subprocess from this checkout) compiles inside a test's time-outs.
    Installed copies (the colcon and pip tests) keep caches of their own.
    """
    from exca_funnel_control.control.kernels import warm_up as warm_up_control
    from exca_plant_sim.kernels import warm_up as warm_up_plant
    warm_up_plant()
    warm_up_control()
