# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The ROS 2 nodes: thin over the runtimes, one per executable."""
