#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The test command: set up, then run the whole suite (unit and ROS integration tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
set +u; . install/setup.bash; set -u
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1
status=0
python -m pytest -q test "$@" || status=$?
if [ "$status" -eq 5 ]; then
  echo 'test: pytest collected no tests' >&2
  exit 1
fi
exit "$status"
