#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Train through ROS 2 from scratch: the 'train' setup of ua2mdc_ros/ros/setups.py (the nodes
# train.launch.py starts): sim_bridge (lock-step, paced by the trainer) + policy_node (explore)
# + trainer_node + monitor, as separate processes. EPISODES (default 600) episodes; the monitor
# prints each outcome, the trainer its success and crash rate on /diagnostics and
# /ua2mdc/training. Checkpoints go to trainer_checkpoints/, from which a rerun resumes: delete
# that folder to start afresh.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
python -m ua2mdc_ros.ros.setups train episodes:="${EPISODES:-600}"
