# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The machine a benchmark ran on, recorded beside every number."""

import os
from pathlib import Path
import platform
import subprocess
import time

import torch

HERE = Path(__file__).resolve().parent


def machine() -> dict:
    cpu = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu': cpu or platform.processor(), 'cores': os.cpu_count(),
            'python': platform.python_version(), 'torch': torch.__version__,
            'omp_num_threads': os.environ.get('OMP_NUM_THREADS', 'unset'),
            'date': time.strftime('%Y-%m-%d %H:%M:%S %Z'),
            'git_commit': subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=HERE,
                                         capture_output=True, text=True).stdout.strip()}
