# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Checks that need the ROS 2 command-line tools or launch (a real ROS 2 install).

They skip where those are absent, as on a machine with only the PyPI wheels.
"""

import importlib.util
from pathlib import Path
import shutil
import subprocess

import pytest

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize('launch_file', sorted((ROOT / 'launch').glob('*.launch.py')),
                         ids=lambda p: p.name)
def test_launch_files_describe_nodes(launch_file):
    pytest.importorskip('launch_ros')
    spec = importlib.util.spec_from_file_location('launch_under_test', launch_file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert description.entities


def test_ros2_cli_lists_the_executables():
    if shutil.which('ros2') is None:
        pytest.skip('the ros2 command-line tools are not installed')
    out = subprocess.run(['ros2', 'pkg', 'executables', 'ua2mdc_ros'], capture_output=True,
                         text=True, timeout=60).stdout
    for exe in ('sim_bridge', 'policy_node', 'trainer_node', 'train', 'evaluate'):
        assert f'ua2mdc_ros {exe}' in out
