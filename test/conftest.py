# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
import os
from pathlib import Path
import sys

import torch

# the package is importable from the checkout as well as from an install
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault('SDL_VIDEODRIVER', 'dummy')
torch.set_num_threads(1)


def load_script(name: str):
    """Return a script of scripts/ as a module (they are not a package), for the tests of it."""
    import importlib.util
    path = Path(__file__).resolve().parents[1] / 'scripts' / f'{name}.py'
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pytest_configure(config):
    # ament_lint's pytest plugin registers these where it is installed; it is not on the registry
    config.addinivalue_line('markers', 'linter: a code style check (ament_flake8, ament_pep257)')
    # the fast suite is `pytest -m "not ros and not slow"` (CONTRIBUTING.md)
    config.addinivalue_line('markers', 'ros: starts ROS 2 nodes or a ROS context (rclpy)')
    config.addinivalue_line('markers', 'slow: takes over ~10 s on a 2-core machine')
