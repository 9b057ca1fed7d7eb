# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Where trainer_node's time goes while it trains one paced lander through ROS (py-spy).

    python bench/experiments/profile_ros_trainer.py --record    # 20 s each, needs py-spy
    python bench/experiments/profile_ros_trainer.py             # the summary, from the records

Records two py-spy profiles of a trainer_node that learns UA2-MDC from one paced lock-step
sim_bridge and an exploring policy_node (bench/ros_training.py's setup): --gil samples only the
thread holding the GIL, the other samples every thread, idle or not. The summary splits the
samples between the ROS thread (spin_once: executor, callbacks, publishing) and the learner's
updates.
"""

import argparse
import collections
from pathlib import Path
import subprocess
import sys

HERE = Path(__file__).resolve().parent
RECORDS = HERE / 'records'
FILES = {'gil': RECORDS / 'ros_trainer_pyspy_gil.txt',
         'all': RECORDS / 'ros_trainer_pyspy_all.txt'}


def record(seconds: int) -> None:
    sys.path.insert(0, str(HERE.parent))
    import tempfile

    import ros_loop
    with tempfile.TemporaryDirectory() as tmp:
        bench = ros_loop.RosBench(Path(tmp))
        try:
            stats, _ = bench.training_stats()
            trainer, _, _ = bench.start_training("''", '-p', 'command_timeout_s:=5.0')
            if not bench.spin_until(lambda: bool(stats) and stats[-1][1]['updates'] > 200, 120):
                raise RuntimeError('the trainer did not start learning')
            for mode, path in FILES.items():
                subprocess.run(['py-spy', 'record', '--pid', str(trainer.pid), '--duration',
                                str(seconds), '--format', 'raw', '-o', str(path),
                                *(['--gil'] if mode == 'gil' else [])], check=True,
                               capture_output=True)
        finally:
            bench.close()


def side(frames) -> str:
    if any('update (' in f or 'train_step' in f for f in frames):
        return 'learner: updates'
    if any('spin_once' in f for f in frames):
        return 'ROS thread: spin_once'
    return 'other'


def shares(mode: str = 'gil') -> dict:
    """Return each side's share of a recorded profile's samples."""
    counts = collections.Counter()
    for line in FILES[mode].read_text().splitlines():
        stack, _, count = line.rpartition(' ')
        counts[side(stack.split(';'))] += int(count)
    total = sum(counts.values())
    return {name: value / total for name, value in counts.items()}


def summary() -> str:
    lines = ['| samples | ROS thread: spin_once | learner: updates | other |',
             '|---|---|---|---|']
    for mode in FILES:
        share = shares(mode)
        lines.append(f"| {'GIL holder' if mode == 'gil' else 'all threads'} | " +
                     ' | '.join(f'{share.get(k, 0.0):.0%}' for k in
                                ('ROS thread: spin_once', 'learner: updates', 'other')) + ' |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--record', action='store_true')
    parser.add_argument('--seconds', type=int, default=20)
    args = parser.parse_args(argv)
    if args.record:
        record(args.seconds)
    print(summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
