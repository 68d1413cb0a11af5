#!/usr/bin/env bash
# Run the test suite the way CI does: set up, isolate ROS 2, run pytest.
#
#   bash scripts/test.sh [pytest args...]     e.g. -k funnel, -m "not slow"
#
# Runs from the repository root (pytest.ini: testpaths = test), so test paths
# given as arguments are relative to the root. Two phases, each given the same
# arguments: first the tests marked serial (real-time ROS processes, pytest.ini)
# one at a time, while the machine is otherwise idle; then the others on
# pytest-xdist workers, one per usable core (EXCA_TEST_WORKERS overrides; 1 runs
# them in this process). The serial phase goes first: on a shared 2-core VM that
# has just run both cores flat out for minutes, the real-time tests miss
# deadlines; a serial test that fails is run once more. Exits 0 if both phases
# passed or found nothing to run (but not both nothing: exit 5 then stays a
# failure), else the first failing phase's code.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
# shellcheck source=scripts/env.sh
source scripts/env.sh

cores="$(python -c 'import os; print(len(os.sched_getaffinity(0)))')"
workers="${EXCA_TEST_WORKERS:-$cores}"
if [ "$workers" -gt 1 ]; then
    # worksteal: an idle worker takes queued tests from a busy one
    spread=(-n "$workers" --dist worksteal)
else
    spread=(-p no:xdist)
fi
rc1=0
# A serial test that fails runs once more (pytest-rerunfailures; the summary names the
# reruns, -rfER): these are real-time tests, and a stall of this shared VM (100 ms and more) can
# miss one of their deadlines. A test that fails twice fails the suite.
python -m pytest -q -p no:xdist --reruns 1 -rfER --phase serial "$@" || rc1=$?
rc2=0
# (each test of test/node also runs once more if it fails: test/conftest.py)
python -m pytest -q -rfER "${spread[@]}" --phase parallel "$@" || rc2=$?
if [ "$rc1" -eq 5 ] && [ "$rc2" -eq 5 ]; then
    echo "test.sh: pytest collected no tests: failing" >&2
    exit 5
fi
for rc in "$rc1" "$rc2"; do
    if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then
        exit "$rc"
    fi
done
exit 0
