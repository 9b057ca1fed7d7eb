# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A/B timing of one update between two checkouts, in alternating subprocesses.

    python bench/experiments/ab_update.py OLD_CHECKOUT NEW_CHECKOUT [--algorithm ua2mdc|td3|ddpg]
        [--threads 1] [--rounds 4] [--old-settings default|tuned] [--new-settings default|tuned]
        [--precision fp32|bf16]
        [--label "what changed" --output bench/experiments/records/NAME.json]

Prints the median update time (ms) of each; used for the before/after rows of RESULTS.md.
`tuned` applies the process settings of policies/cpu.py (loaded from NEW_CHECKOUT, so an old
checkout without that file can run under them too): the same checkout twice, default against
tuned, measures the settings; two checkouts both tuned measure the code alone. --precision: the
updates' (both checkouts' bench/core.py must take it).
"""

import argparse
import json
from pathlib import Path
import statistics
import subprocess
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # bench/: machine
from machine import machine  # noqa: E402

RUN = r"""
import importlib.util, sys, time, torch, numpy as np
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + '/bench')
torch.set_num_threads(int(sys.argv[2]))
if sys.argv[3]:
    spec = importlib.util.spec_from_file_location('cpu_settings', sys.argv[3] + '/policies/cpu.py')
    cpu = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cpu)
    cpu.configure_cpu(int(sys.argv[2]))
import core
agent = core.filled_agent(sys.argv[4], precision=sys.argv[5])
for _ in range(30):
    agent.train_step()
times = []
for _ in range(200):
    started = time.perf_counter()
    agent.train_step()
    times.append(time.perf_counter() - started)
print(np.median(times) * 1000)
"""


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('old')
    parser.add_argument('new')
    parser.add_argument('--algorithm', default='ua2mdc', choices=('ua2mdc', 'td3', 'ddpg'))
    parser.add_argument('--threads', type=int, default=1)
    parser.add_argument('--rounds', type=int, default=4)
    parser.add_argument('--old-settings', choices=('default', 'tuned'), default='default')
    parser.add_argument('--new-settings', choices=('default', 'tuned'), default='default')
    parser.add_argument('--precision', choices=('fp32', 'bf16'), default='fp32')
    parser.add_argument('--label', default='', help='what changed, for the record')
    parser.add_argument('--output', type=Path, help='write the record here (records/)')
    args = parser.parse_args()
    settings = {'old': args.new if args.old_settings == 'tuned' else '',
                'new': args.new if args.new_settings == 'tuned' else ''}
    times = {'old': [], 'new': []}
    for r in range(args.rounds):
        order = (('old', args.old), ('new', args.new))
        for name, path in (order if r % 2 == 0 else order[::-1]):
            out = subprocess.run([sys.executable, '-c', RUN, path, str(args.threads),
                                  settings[name], args.algorithm, args.precision],
                                 capture_output=True, text=True, check=True)
            times[name].append(float(out.stdout.split()[-1]))
    old, new = statistics.median(times['old']), statistics.median(times['new'])
    print(f'threads {args.threads}: old {old:.2f} ms, new {new:.2f} ms per update '
          f'({old / new:.2f}x); rounds {times}')
    if args.output:
        record = {'kind': 'ab_update', 'label': args.label, 'algorithm': args.algorithm,
                  'threads': args.threads, 'precision': args.precision,
                  'old_settings': args.old_settings, 'new_settings': args.new_settings,
                  'before_ms': old, 'after_ms': new, 'speedup': old / new, 'rounds': times,
                  'machine': machine()}
        args.output.write_text(json.dumps(record, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
