# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Time UA2-MDC updates in the trainer's learner process against the calling process.

    python bench/experiments/learner_alone.py              # 5 alternating rounds of 20 s each
    python bench/experiments/learner_alone.py --record     # and records/15_learner_alone.json

Training through ROS runs at about 0.8x in-process `train` (bench/RESULTS.md 4a) with the
learner never idle, so its update rate is the whole story. This times the same `Learner`
doing nothing but updates (transitions stored in advance, 20 updates owed for each, so it
never waits) in the calling process and in a learner process (ua2mdc_ros.runtime.learner_process:
spawned, as trainer_node starts it), in alternating rounds, no ROS at all. The ratio of the
two in each round says whether the process itself costs anything.
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import time

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent.parent))

from machine import machine  # noqa: E402
import numpy as np  # noqa: E402
from policies.buffer import Transition  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from policies.files.checkpoint import make_agent  # noqa: E402
from policies.registry import default_config  # noqa: E402
from ua2mdc_ros.runtime.learner import Learner  # noqa: E402
from ua2mdc_ros.runtime.learner_process import LearnerProcess  # noqa: E402
from ua2mdc_ros.runtime.learner_settings import learner_settings  # noqa: E402

OBS, LOW, HIGH = 8, (-1.0, -1.0), (1.0, 1.0)   # the lander's sizes and bounds
TRANSITIONS = 2000
UPDATES_PER_TRANSITION = 20.0    # 40,000 owed: more than any round pays
RECORD = HERE / 'records' / '15_learner_alone.json'


def transitions(count: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    return [Transition(rng.normal(size=OBS).astype(np.float32),
                       rng.uniform(-1, 1, size=2).astype(np.float32), float(rng.normal()),
                       rng.normal(size=OBS).astype(np.float32), bool(rng.random() < 0.01),
                       False) for _ in range(count)]


def in_process_rate(data: list, seconds: float) -> float:
    """Updates/s of a Learner in this process."""
    config = default_config('ua2mdc', buffer_size=100_000)
    learner = Learner(make_agent('ua2mdc', OBS, list(LOW), list(HIGH), config, seed=0),
                      UPDATES_PER_TRANSITION, None, max_updates_owed=1e9)
    learner.store(data)
    learner.agent.warm_up()
    learner.run_owed_updates(20)      # the first updates allocate
    started, updates = time.monotonic(), 0
    while time.monotonic() - started < seconds:
        updates += learner.run_owed_updates(1)
    return updates / (time.monotonic() - started)


def next_status(learner: LearnerProcess, previous) -> tuple:
    """Wait for a status report other than `previous`; -> (when it was seen, updates)."""
    while learner.status is None or learner.status is previous:
        time.sleep(0.002)
    return time.monotonic(), learner.status[0]['updates']


def process_rate(data: list, seconds: float) -> float:
    """Updates/s of a Learner in a learner process, from its own reports."""
    settings = learner_settings(b'k' * 32, algorithm='ua2mdc', observation_size=OBS,
                                action_low=list(LOW), action_high=list(HIGH),
                                updates_per_transition=UPDATES_PER_TRANSITION,
                                max_updates_owed=1e9, buffer_size=100_000,
                                checkpoint_dir='none', resume=False)
    learner = LearnerProcess(settings, on_news=lambda: None, log=lambda level, text: None)
    try:
        learner.send(data)
        if not learner.learning.wait(120):
            raise RuntimeError('the learner process did not start learning')
        t0, u0 = next_status(learner, None)
        time.sleep(seconds)
        t1, u1 = next_status(learner, learner.status)
        return (u1 - u0) / (t1 - t0)
    finally:
        learner.stop(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--record', action='store_true')
    args = parser.parse_args()
    configure_cpu(1)
    data = transitions(TRANSITIONS)
    rounds = []
    for k in range(args.rounds):
        order = ('in_process', 'process') if k % 2 == 0 else ('process', 'in_process')
        row = {}
        for way in order:
            row[way] = (in_process_rate if way == 'in_process' else process_rate)(
                data, args.seconds)
        row['ratio'] = row['process'] / row['in_process']
        rounds.append(row)
        print(f"round {k + 1}: in-process {row['in_process']:.1f} updates/s, learner process "
              f"{row['process']:.1f}: {row['ratio']:.2f}", flush=True)
    ratios = [r['ratio'] for r in rounds]
    print(f'median ratio {statistics.median(ratios):.2f} '
          f'(rounds {min(ratios):.2f}-{max(ratios):.2f})')
    if args.record:
        record = {'kind': 'learner_alone', 'machine': machine(), 'seconds': args.seconds,
                  'rounds': rounds, 'median_ratio': statistics.median(ratios)}
        RECORD.write_text(json.dumps(record, indent=1) + '\n')
        print(f'wrote {RECORD}')


if __name__ == '__main__':
    main()
