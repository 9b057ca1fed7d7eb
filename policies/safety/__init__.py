# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""What keeps a trained policy safe in flight: the crash alarm, the uncertainty shield, a crowd."""
