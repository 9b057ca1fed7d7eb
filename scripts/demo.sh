#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The main job: set up, then fly the windy lander under ROS 2 with the shipped policy.
# sim_bridge (real time, 50 Hz), policy_node and monitor run as separate processes, started from
# where `ros2 run ua2mdc_ros <exe>` finds them. EPISODES (default 5) landings, then a summary.
# RECORD=flight.mcap also records the flight (the recorder node) to that MCAP file.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
EPISODES=${EPISODES:-5}
MODE=${MODE:-realtime}
echo "demo: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, $EPISODES episodes, $MODE mode" >&2
"$bin/policy_node" --ros-args --params-file "$params" &
policy=$!
trap 'kill -INT $policy 2>/dev/null || true; wait $policy 2>/dev/null || true' EXIT
"$bin/monitor" --ros-args -p episodes:="$EPISODES" &
monitor=$!
recorder=
if [ -n "${RECORD:-}" ]; then
  "$bin/recorder" --ros-args -p output:="$RECORD" -p episodes:="$EPISODES" &
  recorder=$!
fi
"$bin/sim_bridge" --ros-args --params-file "$params" -p episodes:="$EPISODES" -p mode:="$MODE"
wait $monitor
if [ -n "$recorder" ]; then
  wait $recorder
  echo "demo: flight recorded to $RECORD (python -m ua2mdc_ros.recording $RECORD replays it)" >&2
fi
