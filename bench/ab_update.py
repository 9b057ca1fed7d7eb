"""A/B timing of one UA2-MDC update between two checkouts, in alternating subprocesses.

    python bench/ab_update.py OLD_CHECKOUT NEW_CHECKOUT [--threads 1] [--rounds 4]

Prints the median update time (ms) of each; used for the before/after rows of RESULTS.md.
"""

import argparse
import statistics
import subprocess
import sys

RUN = r'''
import sys, time, torch, numpy as np
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + '/bench')
torch.set_num_threads(int(sys.argv[2]))
import core
agent = core.filled_agent()
for _ in range(30):
    agent.train_step()
times = []
for _ in range(200):
    started = time.perf_counter()
    agent.train_step()
    times.append(time.perf_counter() - started)
print(np.median(times) * 1000)
'''


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('old')
    parser.add_argument('new')
    parser.add_argument('--threads', type=int, default=1)
    parser.add_argument('--rounds', type=int, default=4)
    args = parser.parse_args()
    times = {'old': [], 'new': []}
    for r in range(args.rounds):
        order = (('old', args.old), ('new', args.new))
        for name, path in (order if r % 2 == 0 else order[::-1]):
            out = subprocess.run([sys.executable, '-c', RUN, path, str(args.threads)],
                                 capture_output=True, text=True, check=True)
            times[name].append(float(out.stdout.split()[-1]))
    old, new = statistics.median(times['old']), statistics.median(times['new'])
    print(f'threads {args.threads}: old {old:.2f} ms, new {new:.2f} ms per update '
          f'({old / new:.2f}x); rounds {times}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
