# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
import os
import sys
from pathlib import Path

import torch

# the package is importable from the checkout as well as from an install
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault('SDL_VIDEODRIVER', 'dummy')
torch.set_num_threads(1)
