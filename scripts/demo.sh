#!/usr/bin/env bash
# The hardware-in-the-loop demo in one command, on a fresh machine:
#
#   bash scripts/demo.sh [exca_eval demo options...]
#   e.g. bash scripts/demo.sh --controller C1 --scenario step --passes 2 --out out/demo
#
# 1. scripts/bootstrap.sh: creates .venv and installs the pinned requirements and the
#    package (its console scripts plant_sim and funnel_controller land on PATH);
# 2. scripts/env.sh: loopback-only DDS discovery, a ROS_DOMAIN_ID of this shell's own,
#    a temporary ROS_LOG_DIR;
# 3. exca_eval demo (exca_funnel_control/evaluation/demo.py): both nodes as separate processes,
#    a leveling trajectory, metrics, figures and a rosbag2/MCAP recording in out/demo/.
#
# Relative --out paths are taken from the repository root. Exits with the demo's
# status: 0 clean run, 1 the run failed or was not clean (a fault, a node's exit
# code, shared memory left behind), 2 bad options.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
# shellcheck source=scripts/env.sh
source scripts/env.sh
exec exca_eval demo "$@"
