# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The vehicle contract's numbers and rules, written once (torch-free).

The sizes a vehicle, checkpoint or message may have: checkpoints, the nodes' parameters and the
vehicles' declarations are all checked against these, so a malformed or malicious input is
refused before anything is built from it. And when an action is within a vehicle's bounds, and
when two vehicles' sizes and bounds are the same: the sim bridge, the policy, the trainer's
intake and the checkpoints all ask here, with one tolerance.
"""

import math

import numpy as np

MAX_OBS_DIM = 10_000          # observation values per message
MAX_ACTION_DIM = 64           # command values per message
MAX_PARAMETERS = 50_000_000   # trainable parameters a checkpoint may ask for
# the poison limit: an observation or reward beyond +- this never reaches a network or memory
DEFAULT_MAX_VALUE_ABS = 1e4
# how far past a bound a value still counts as within it, as a share of the bound's range (at
# least 1): bounds and commands cross the wire as float32, so a value exactly on a bound may
# come back a few ulps beyond it; a real overshoot is far larger
BOUND_SLACK = 1e-6


def bound_slack(action_low, action_high) -> np.ndarray:
    """Return, per action, how far past its bounds a value still counts as within them."""
    low, high = np.asarray(action_low, np.float64), np.asarray(action_high, np.float64)
    return BOUND_SLACK * np.maximum(high - low, 1.0)


def within_bounds(action, action_low, action_high) -> bool:
    """Whether an action has the bounds' size, is finite and lies within them (up to the slack)."""
    action = np.asarray(action, np.float64).reshape(-1)
    low, high = np.asarray(action_low, np.float64), np.asarray(action_high, np.float64)
    if action.shape != low.shape or not np.all(np.isfinite(action)):
        return False
    slack = bound_slack(low, high)
    return bool(np.all(action >= low - slack) and np.all(action <= high + slack))


def same_vehicle(obs_dim, action_low, action_high, other_obs_dim, other_low, other_high) -> bool:
    """Whether two vehicles have the same observation size and action bounds (up to the slack)."""
    low, high = np.asarray(action_low, np.float64), np.asarray(action_high, np.float64)
    other_low, other_high = (np.asarray(b, np.float64) for b in (other_low, other_high))
    if obs_dim != other_obs_dim or not low.shape == high.shape == other_low.shape == \
            other_high.shape:
        return False
    slack = bound_slack(other_low, other_high)
    return bool(np.all(np.abs(low - other_low) <= slack) and
                np.all(np.abs(high - other_high) <= slack))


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


def check_observation(obs, obs_dim: int, name: str = 'observation') -> np.ndarray:
    """Obs as a flat float32 array of obs_dim finite values, or ValueError saying why not."""
    array = np.asarray(obs, dtype=np.float32).reshape(-1)
    if array.shape != (obs_dim,):
        raise ValueError(f'{name} must have {obs_dim} values, got {array.size}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} has non-finite values: {array.tolist()}')
    return array
