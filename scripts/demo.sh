#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The main job: set up, then fly the windy lander under ROS 2 with the shipped policy.
# The 'demo' setup of ua2mdc_ros/ros/setups.py (the nodes lander_demo.launch.py starts): sim_bridge
# (real time, 50 Hz), policy_node and monitor as separate processes, from where
# `ros2 run ua2mdc_ros <exe>` finds them. EPISODES (default 5) landings, then a summary.
# MODE=lockstep flies as fast as the loop allows; RECORD=flight.mcap also records the flight.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
EPISODES=${EPISODES:-5}
MODE=${MODE:-realtime}
echo "demo: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, $EPISODES episodes, $MODE mode" >&2
python -m ua2mdc_ros.ros.setups demo episodes:="$EPISODES" mode:="$MODE" record:="${RECORD:-}"
if [ -n "${RECORD:-}" ]; then
  echo "demo: flight recorded to $RECORD (python -m ua2mdc_ros.logs.recording $RECORD replays it)" >&2
fi
