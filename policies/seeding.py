# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The one seeding function, and named random streams for the parts that own a generator."""

import random
import zlib

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    """Seed the global RNGs that network initialisation and parameter noise draw from."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_for(seed: int, stream: str) -> np.random.Generator:
    """
    Return an independent generator per (seed, stream).

    The replay buffer and the condition schedule each own one, so adding draws to one never shifts
    the other.
    """
    return np.random.default_rng([seed % 2**63, zlib.crc32(stream.encode())])
