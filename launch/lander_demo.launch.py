# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Fly the windy lander with the shipped policy (for ROS 2 installs that have ros2 launch)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory('ua2mdc_ros'), 'config', 'lander.yaml')
    namespace = LaunchConfiguration('namespace')
    episodes = LaunchConfiguration('episodes')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='lander'),
        DeclareLaunchArgument('episodes', default_value='5'),
        Node(package='ua2mdc_ros', executable='policy_node', namespace=namespace,
             parameters=[params]),
        Node(package='ua2mdc_ros', executable='monitor', namespace=namespace,
             parameters=[{'episodes': episodes}], output='screen'),
        Node(package='ua2mdc_ros', executable='sim_bridge', namespace=namespace,
             parameters=[params, {'episodes': episodes, 'mode': 'realtime'}], output='screen'),
    ])
