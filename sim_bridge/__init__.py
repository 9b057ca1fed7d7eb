# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Simulator side: the windy Lunar Lander (gymnasium), a point mass, and the bridge that flies them.

Import the module you need (sim_bridge.windy_lander, sim_bridge.episode_seeds, ...): nothing is
imported here, so that what only needs the fixed episode seeds (a policy node with the onnx
backend) never loads gymnasium or torch.
"""
