# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Sourced by demo.sh and train_ros.sh: set up, enter the venv and the colcon install, and pick a
# private ROS domain.
bash scripts/setup.sh
. .venv/bin/activate
set +u; . install/setup.bash; set -u
export OMP_NUM_THREADS=1 SDL_VIDEODRIVER=dummy
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( RANDOM % 100 + 100 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
