# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""A policy's files: checkpoints (and resume state), crowd files and the ONNX decision graph."""
