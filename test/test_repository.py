# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The repository stays cheap to clone: no large files, no training state."""

from pathlib import Path
import shutil
import subprocess

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_FILE_BYTES = 20 * 10**6   # per tracked file
# What a clone of main fetches, packed as git sends it. The goal was 515 MiB; the crowd's
# shipment (its models twice and its flight logs, 30 MB) had already brought it to 526.6 MiB,
# and history is never rewritten, so the budget holds it there: a few MiB for code and logs.
HISTORY_BUDGET_MIB = 530


def tracked_files():
    if shutil.which('git') is None:
        pytest.skip('git is not installed')
    listed = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True)
    if listed.returncode != 0:
        pytest.skip('not a git checkout')
    return [ROOT / name for name in listed.stdout.decode().split('\0') if name]


def test_no_tracked_file_is_over_20_mb():
    large = [f'{p.relative_to(ROOT)} ({p.stat().st_size / 1e6:.1f} MB)'
             for p in tracked_files() if p.is_file() and p.stat().st_size > MAX_FILE_BYTES]
    assert not large, f'tracked files over 20 MB: {large}'


def test_no_training_state_is_tracked_in_any_form():
    """
    Training state never enters git: no resume state, whole or in pieces, no replay memory.

    Runs park in the user's cache folder (scripts/run_experiments.py --park). No .npz either:
    a replay memory is state, and a flight log (the crash alarm's raw data) regenerates from its
    checkpoint and seeds (results/README.md says how). Held against the tree, and against what
    .gitignore keeps out.
    """
    def training_state(path: Path) -> bool:
        return (path.name.startswith('resume') and path.suffix != '.log') or \
            path.suffix in ('.parked', '.npz')
    tracked = [str(p.relative_to(ROOT)) for p in tracked_files() if training_state(p)]
    assert not tracked, tracked
    probes = ['results/runs/x/resume.pt', 'results/runs/x/resume.prev.pt',
              'results/runs/x/resume.pt.000', 'results/runs/x/resume.pt.parked',
              'results/runs/x/resume.zip', 'elsewhere/resume.pt', 'x/state.parked',
              'results/runs/x/resume_1.pt', 'results/runs/x/resume-state.tar.gz',
              'results/runs/x/replay.npz', 'results/alarm/x/calibration_flights.npz']
    ignored = subprocess.run(['git', 'check-ignore', '--no-index', *probes], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    assert sorted(ignored) == sorted(probes)


@pytest.mark.slow
def test_the_history_a_clone_fetches_stays_within_its_budget():
    tracked_files()   # skips without git or outside a checkout
    if subprocess.run(['git', 'rev-parse', '--is-shallow-repository'], cwd=ROOT,
                      capture_output=True, text=True).stdout.strip() == 'true':
        pytest.skip('a shallow clone holds only part of the history')
    packing = subprocess.Popen(['git', 'pack-objects', '--revs', '--stdout', '-q'], cwd=ROOT,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    packing.stdin.write(b'HEAD\n')
    packing.stdin.close()
    size = sum(len(chunk) for chunk in iter(lambda: packing.stdout.read(1 << 20), b''))
    assert packing.wait() == 0
    assert size / 2**20 <= HISTORY_BUDGET_MIB, \
        f'a clone fetches {size / 2**20:.1f} MiB of history, over the {HISTORY_BUDGET_MIB} MiB ' \
        'budget: keep regenerable and training files out of git (results/README.md)'


def test_the_installed_environment_finds_the_message_packages():
    """After `. install/setup.bash`, the ament index (ros2 interface, ros2 pkg) sees std_msgs."""
    import os
    import sys
    setup = ROOT / 'install' / 'setup.bash'
    if shutil.which('bash') is None or not setup.exists():
        pytest.skip('not built (colcon build)')
    env = {k: v for k, v in os.environ.items()
           if k not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH')}
    script = ('from ament_index_python.packages import get_package_prefix as prefix; '
              "print(*(prefix(p) for p in ('std_msgs', 'diagnostic_msgs', 'ua2mdc_ros')))")
    found = subprocess.run(['bash', '-c', f'set +u; . "{setup}" && "{sys.executable}" -c '
                            f'"{script}"'], env=env, capture_output=True, text=True)
    assert found.returncode == 0, found.stderr
    std_msgs, diagnostic_msgs, ours = found.stdout.split()
    assert Path(ours) == ROOT / 'install' / 'ua2mdc_ros'
    for prefix, name in ((std_msgs, 'std_msgs'), (diagnostic_msgs, 'diagnostic_msgs')):
        assert (Path(prefix) / 'share' / name / 'package.xml').exists()
