# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Many vehicles, one trainer: transitions collected, stored and learned per second.

    python bench/vehicles.py                 # 1, 2 and 4 landers, paced and unpaced
    python bench/vehicles.py --seconds 20    # shorter windows

Each vehicle is a lock-step sim_bridge with its own policy_node (explore, untrained TD3
weights: random actions, so the policy's cost is the same for every N) in its own namespace;
one trainer_node (UA2-MDC, 1 update per transition) learns from all. Paced: the bridges wait
for the trainer (max_unlearned 4), the default. Unpaced: they step as fast as their policies
answer (max_unlearned 0), so the trainer's intake is what is measured. The rates are read off
/ua2mdc/training over a window after a warm-up: collected = transitions received (plus those
lost, which the seq numbers count), stored, and updates. Stores the 'vehicles' section of
results.json; run it on a quiet machine.
"""

import argparse
import json
from pathlib import Path
import sys
import tempfile

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))


def measure(bench, vehicles: int, paced: bool, seconds: float, warmup: float) -> dict:
    names = [f'/lander_{i}' for i in range(vehicles)]
    stats, sub = bench.training_stats()
    bench.start('trainer_node', '-p', "checkpoint_dir:=''", '-p', 'buffer_size:=200000',
                '-p', f'vehicle_namespaces:=[{", ".join(names)}]')
    for index, name in enumerate(names):
        bench.start('policy_node', '-r', f'__ns:={name}', '-p', 'mode:=explore', '-p',
                    'checkpoint:=none', '-p', 'follow_trainer:=true', '-p', 'algorithm:=td3',
                    '-p', f'seed:={index}')
        bench.start('sim_bridge', '-r', f'__ns:={name}', '-p', f'seed:={index}', '-p',
                    f'max_unlearned:={4 if paced else 0}', '-p', 'command_timeout_s:=5.0')
    first, last, dt = bench.training_window(stats, sub, warmup, seconds)

    def rate(key):
        return sum(last[f'{n}/{key}'] - first[f'{n}/{key}'] for n in names) / dt
    return {'vehicles': vehicles, 'paced': paced, 'seconds': dt,
            'collected_per_s': rate('received') + rate('lost'),
            'stored_per_s': rate('stored'), 'lost_per_s': rate('lost'),
            'updates_per_s': (last['updates'] - first['updates']) / dt,
            'updates_owed_end': last['updates_owed'],
            'updates_forgone_per_s': (last['updates_forgone'] - first['updates_forgone']) / dt,
            'per_vehicle_collected_per_s': [
                (last[f'{n}/received'] - first[f'{n}/received']) / dt for n in names]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--warmup', type=float, default=10.0)
    parser.add_argument('--counts', type=int, nargs='+', default=[1, 2, 4])
    parser.add_argument('--output', type=Path, default=HERE / 'results.json')
    args = parser.parse_args(argv)
    from machine import machine
    import report
    from ros_loop import RosBench
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bench = RosBench(Path(tmp))
        try:
            for paced in (True, False):
                for count in args.counts:
                    rows.append(measure(bench, count, paced, args.seconds, args.warmup))
                    print(json.dumps(rows[-1]), flush=True)
        finally:
            bench.close()
    report.store_section(args.output, 'vehicles', {'machine': machine(), 'rows': rows})
    return 0


if __name__ == '__main__':
    sys.exit(main())
