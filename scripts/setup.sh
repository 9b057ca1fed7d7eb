#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Set up everything from the repository: a venv in .venv, the pinned packages, a colcon build.
# Idempotent: a second run reuses the venv and rebuilds the package.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
. .venv/bin/activate
# pip warns about this machine's extra local index once per package: keep the log readable
quiet_pip() { python -m pip install --quiet "$@" 2> >(grep -v 'is ignored: it is neither' >&2); }
quiet_pip --upgrade pip
quiet_pip -r requirements.txt
# colcon must see an ament_python package, or install/setup.bash will not set AMENT_PREFIX_PATH
colcon list | grep -q '(ros.ament_python)' || { echo 'colcon does not see an ament_python package' >&2; exit 1; }
colcon build --symlink-install --event-handlers console_direct- > /dev/null
echo "setup: venv .venv, package built into install/" >&2
