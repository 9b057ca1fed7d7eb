# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The sizes a vehicle, checkpoint or message may have, written once (torch-free).

Checkpoints, the nodes' parameters and the vehicles' declarations are all checked against
these, so a malformed or malicious input is refused before anything is built from it.
"""

MAX_OBS_DIM = 10_000          # observation values per message
MAX_ACTION_DIM = 64           # command values per message
MAX_PARAMETERS = 50_000_000   # trainable parameters a checkpoint may ask for
# the poison limit: an observation or reward beyond +- this never reaches a network or memory
DEFAULT_MAX_VALUE_ABS = 1e4
