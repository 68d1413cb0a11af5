#!/usr/bin/env bash
# Run the test suite the way CI does: set up, isolate ROS 2, run pytest.
#
#   bash scripts/test.sh [pytest args...]     e.g. -k funnel, -m "not slow"
#
# Runs from the repository root (pytest.ini: testpaths = test), so test paths
# given as arguments are relative to the root. Exits with pytest's code; exit
# 5 (no tests collected) stays a failure.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
# shellcheck source=scripts/env.sh
source scripts/env.sh

rc=0
python -m pytest -q "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "test.sh: pytest collected no tests: failing" >&2
fi
exit "$rc"
