# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""One environment step: what vehicles send and the replay memory stores (no torch needed)."""

from typing import NamedTuple

import numpy as np


class Transition(NamedTuple):
    """One environment step, in the vehicle's units. Terminated and truncated stay apart."""

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
