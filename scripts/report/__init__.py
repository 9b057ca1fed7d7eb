# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The sections of results/README.md, one module per table family (scripts/make_results.py)."""
