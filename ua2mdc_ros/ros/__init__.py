# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""ROS plumbing shared by the nodes: QoS, parameters, messages, the setups."""
