# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Train through ROS: sim_bridge (lock-step) + policy_node (explore) + trainer_node."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory('ua2mdc_ros'), 'config', 'lander.yaml')
    return LaunchDescription([
        Node(package='ua2mdc_ros', executable='trainer_node', parameters=[params],
             output='screen'),
        Node(package='ua2mdc_ros', executable='policy_node', namespace='lander',
             parameters=[params, {'mode': 'explore'}]),
        Node(package='ua2mdc_ros', executable='sim_bridge', namespace='lander',
             parameters=[params, {'mode': 'lockstep'}], output='screen'),
    ])
