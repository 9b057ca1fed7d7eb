# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Train through ROS from scratch: the 'train' setup of ua2mdc_ros/ros/setups.py."""

from ua2mdc_ros.ros.setups import launch_description


def generate_launch_description():
    return launch_description('train')
