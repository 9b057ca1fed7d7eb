# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The command-line tools: train, evaluate, export, make_crowd, shield, docs."""
