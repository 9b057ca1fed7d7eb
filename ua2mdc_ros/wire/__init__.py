# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The wire contract: message layouts, episode events, signed weights."""
