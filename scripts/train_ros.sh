#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Train through ROS 2: sim_bridge (lock-step) + policy_node (explore) + trainer_node, as separate
# processes, from scratch. EPISODES (default 600) episodes; the monitor prints each outcome, the
# trainer its success and crash rate on /diagnostics and /ua2mdc/training. Checkpoints go to
# trainer_checkpoints/, from which a rerun resumes: delete that folder to start afresh.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
EPISODES=${EPISODES:-600}
"$bin/trainer_node" --ros-args --params-file "$params" &
trainer=$!
"$bin/policy_node" --ros-args --params-file "$params" -p mode:=explore -p checkpoint:=none &
policy=$!
trap 'kill -INT $policy $trainer 2>/dev/null || true; wait $policy $trainer 2>/dev/null || true' EXIT
"$bin/monitor" --ros-args -p episodes:="$EPISODES" &
monitor=$!
"$bin/sim_bridge" --ros-args --params-file "$params" -p episodes:="$EPISODES" -p mode:=lockstep \
  -p max_unlearned:=4
wait $monitor
