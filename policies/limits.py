# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The sizes a vehicle, checkpoint or message may have, written once (torch-free).

Checkpoints, the nodes' parameters and the vehicles' declarations are all checked against
these, so a malformed or malicious input is refused before anything is built from it.
"""

import math

MAX_OBS_DIM = 10_000          # observation values per message
MAX_ACTION_DIM = 64           # command values per message
MAX_PARAMETERS = 50_000_000   # trainable parameters a checkpoint may ask for
# the poison limit: an observation or reward beyond +- this never reaches a network or memory
DEFAULT_MAX_VALUE_ABS = 1e4


def check_vehicle_fields(obs_dim, action_low, action_high) -> None:
    """Raise ValueError unless a file's vehicle fields are an observation size and bounds."""
    if not isinstance(obs_dim, int) or isinstance(obs_dim, bool) or \
            not 1 <= obs_dim <= MAX_OBS_DIM:
        raise ValueError(f'obs_dim must be an integer in [1, {MAX_OBS_DIM}], got {obs_dim!r}'
                         [:200])
    bounds = [action_low, action_high]
    if not all(isinstance(b, list) and 1 <= len(b) <= MAX_ACTION_DIM and
               all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in b) for b in bounds) or len(bounds[0]) != len(bounds[1]):
        raise ValueError(f'action bounds must be two lists of 1-{MAX_ACTION_DIM} finite numbers '
                         'of one length')
