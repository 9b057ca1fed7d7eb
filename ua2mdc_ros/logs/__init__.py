# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Logs and recordings: episode logs, landing logs, flight logs, MCAP recordings."""
