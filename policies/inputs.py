# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Input checks shared by every decision path (torch-free, for the ONNX policy backend too)."""

import numpy as np


def check_observation(obs, obs_dim: int, name: str = 'observation') -> np.ndarray:
    """Obs as a flat float32 array of obs_dim finite values, or ValueError saying why not."""
    array = np.asarray(obs, dtype=np.float32).reshape(-1)
    if array.shape != (obs_dim,):
        raise ValueError(f'{name} must have {obs_dim} values, got {array.size}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} has non-finite values: {array.tolist()}')
    return array
