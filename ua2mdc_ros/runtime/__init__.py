# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""What the nodes run, ROS-free: decisions and weights, the intake, the learner."""
