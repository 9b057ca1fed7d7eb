# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Sourced by demo.sh and train_ros.sh: set up, enter the venv and the colcon install, pick a
# private ROS domain, and find the executables where `ros2 run ua2mdc_ros <exe>` looks.
bash scripts/setup.sh
. .venv/bin/activate
set +u; . install/setup.bash; set -u
export OMP_NUM_THREADS=1 SDL_VIDEODRIVER=dummy
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( RANDOM % 100 + 100 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
prefix=$(python -c "from ament_index_python.packages import get_package_prefix as p; print(p('ua2mdc_ros'))")
bin="$prefix/lib/ua2mdc_ros"
params="$prefix/share/ua2mdc_ros/config/lander.yaml"
