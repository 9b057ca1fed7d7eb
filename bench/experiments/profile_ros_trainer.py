# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Where the trainer's learner process spends its time while it trains one paced lander (py-spy).

    python bench/experiments/profile_ros_trainer.py --record    # 20 s, needs py-spy
    python bench/experiments/profile_ros_trainer.py             # the summary, from the record

Records a py-spy profile of trainer_node's learner process (ua2mdc_ros.runtime.learner_process)
while it learns UA2-MDC from one paced lock-step sim_bridge and an exploring policy_node
(bench/ros_training.py's setup), every sample of every thread at work (a queue feeder thread
waiting is left out). The summary splits them between the updates, taking transitions in (receive,
store), reporting (learned counts, statistics, weights) and the rest.
"""

import argparse
import collections
from pathlib import Path
import subprocess
import sys

HERE = Path(__file__).resolve().parent
RECORDS = HERE / 'records'
RECORD = RECORDS / 'ros_learner_pyspy.txt'
SIDES = ('updates', 'taking transitions in', 'reporting', 'other')


def learner_pid(trainer_pid: int) -> int:
    """Return the pid of trainer_node's learner process (multiprocessing's spawn child)."""
    found = subprocess.run(['pgrep', '-P', str(trainer_pid), '-f', 'spawn_main'],
                           capture_output=True, text=True).stdout.split()
    if len(found) != 1:
        raise RuntimeError(f'expected one learner process under {trainer_pid}, found {found}')
    return int(found[0])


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
            subprocess.run(['py-spy', 'record', '--pid', str(learner_pid(trainer.pid)),
                            '--duration', str(seconds), '--rate', '200', '--format', 'raw',
                            '-o', str(RECORD)], check=True, capture_output=True)
        finally:
            bench.close()


def side(stack: str) -> str:
    if stack.split(';')[-1].startswith('Condition.wait'):
        return 'idle'   # a queue's feeder thread waiting for work (py-spy counts it active)
    if 'train_step' in stack or 'run_owed_updates' in stack:
        return 'updates'
    if 'LearnerService.receive' in stack or 'store (' in stack:
        return 'taking transitions in'
    if 'report (' in stack or 'publish_weights' in stack or 'ship_and_keep' in stack:
        return 'reporting'
    return 'other'


def shares() -> dict:
    """Return each side's share of the recorded profile's samples."""
    counts = collections.Counter()
    for line in RECORD.read_text().splitlines():
        stack, _, count = line.rpartition(' ')
        counts[side(stack)] += int(count)
    total = sum(counts[name] for name in SIDES)
    return {name: counts[name] / total for name in SIDES}


def summary() -> str:
    share = shares()
    return '\n'.join(['| ' + ' | '.join(SIDES) + ' |', '|' + '---|' * len(SIDES),
                      '| ' + ' | '.join(f'{share[k]:.0%}' for k in SIDES) + ' |'])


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
