#!/usr/bin/env bash
# Set up the development environment of exca_funnel_control; safe to re-run.
#
#   bash scripts/bootstrap.sh        (from any directory)
#
# 1. creates <repo>/.venv with python3 if it is missing ($PYTHON overrides),
# 2. installs requirements.txt with the exact versions of constraints.txt,
#    with uv (pinned below; pip installs it first): it resolves the same set of
#    wheels as pip, downloads them in parallel and compiles no bytecode up front,
#    so a fresh venv takes about 40 s where pip took 3.5 min on a slow 2-core VM,
# 3. installs the project itself, editable (uv pip install -e): tests and tools
#    then run the checkout's code and find config/ through the real lookup in
#    exca_funnel_control/model/resources.py (its source-checkout branch; editable
#    installs install no data files, so no stale copy of config/ can shadow
#    the checkout). The installed layouts (colcon, pip) are built and checked
#    by test/system/test_packaging.py.
# Steps 2-3 are skipped while a stamp in the venv matches the hash of the
# files that define them and the project is still installed.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
# the installer of step 2 (a tool, not a dependency of the project: not in requirements.txt)
UV_VERSION=0.13.8
STAMP="$VENV/.exca_bootstrap.sha256"

if [ ! -x "$VENV/bin/python" ]; then
    echo "bootstrap: creating $VENV" >&2
    "${PYTHON:-python3}" -m venv "$VENV"
fi
PY="$VENV/bin/python"

# One bootstrap at a time per venv (parallel shells, CI): pip is not safe to
# run twice at once in one environment.
if command -v flock >/dev/null 2>&1; then
    exec 9>"$VENV/.exca_bootstrap.lock"
    flock 9
fi

want="$(cd "$ROOT" && { "$PY" -VV; echo "uv $UV_VERSION"; cat requirements.txt constraints.txt setup.py setup.cfg package.xml; } | sha256sum | cut -d' ' -f1)"
have="$(cat "$STAMP" 2>/dev/null || true)"
if [ "$want" = "$have" ] && "$PY" -c 'import importlib.metadata as m; m.distribution("exca_funnel_control")' 2>/dev/null; then
    exit 0
fi

echo "bootstrap: installing requirements into $VENV" >&2
export PIP_DISABLE_PIP_VERSION_CHECK=1
# -q keeps the log short; pip and uv still print warnings and errors. uv reads PyPI
# only (not pip's configuration): where it cannot be had or cannot install, pip does
# the same install.
if "$PY" -m pip install -q "uv==$UV_VERSION" \
        && "$VENV/bin/uv" pip install -q --python "$PY" \
            -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt"; then
    INSTALL=("$VENV/bin/uv" pip install -q --python "$PY")
else
    echo "bootstrap: uv failed; installing with pip" >&2
    "$PY" -m pip install -q -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt"
    INSTALL=("$PY" -m pip install -q)
fi
# No build isolation: build with the venv's pinned setuptools (< 80), offline.
"${INSTALL[@]}" --no-deps --no-build-isolation -e "$ROOT"
echo "$want" > "$STAMP"
echo "bootstrap: done" >&2
