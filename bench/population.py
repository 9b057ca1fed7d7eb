# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A five-seed sweep: one process training a population against five single runs on two cores.

    python bench/population.py                  # 5 seeds, 8 episodes each
    python bench/population.py --episodes 4     # shorter

The same work each way: seed k of a population is seed k trained alone, bit for bit (tested in
test/test_training.py), so every way below with 1 torch thread flies the same episodes and takes
the same updates. With 2 threads torch sums in another order: other episodes, compared at equal
work (its wall time scaled by the 1-thread ways' steps over its own).
Timed, each from fresh processes (imports and torch.compile included, as a user would see it):
- the five seeds as five single runs one after another (1 thread): five times the mean seed's
  wall time, the unit of the target "5 seeds in <= 2x the wall time of one seed";
- the five seeds as five single runs, two at a time (1 thread each), as scripts/run_experiments.py
  schedules them on two cores;
- the five seeds as one population (`train --seeds`), with 1 and with 2 torch threads.
Stores the 'population' section of results.json; run it on a quiet machine.
"""

import argparse
import csv
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SEEDS = (0, 1, 2, 3, 4)


def train_command(seeds, episodes: int, threads: int, output: str) -> list:
    chosen = ['--seed', str(seeds[0])] if len(seeds) == 1 else \
        ['--seeds', *map(str, seeds)]
    return [sys.executable, '-m', 'ua2mdc_ros.tools.train', '--algorithm', 'ua2mdc', *chosen,
            '--episodes', str(episodes), '--torch-threads', str(threads),
            '--checkpoint-every', str(episodes), '--output-dir', output]


def run_at_most(commands, jobs: int) -> float:
    """Run the commands, at most `jobs` at a time, in order -> wall seconds for all."""
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    started, waiting, running = time.monotonic(), list(commands), []
    while waiting or running:
        while waiting and len(running) < jobs:
            running.append(subprocess.Popen(waiting.pop(0), env=env,
                                            stdout=subprocess.DEVNULL,
                                            stderr=subprocess.DEVNULL))
        for process in list(running):
            if process.poll() is not None:
                if process.returncode != 0:
                    raise RuntimeError(f'{process.args} failed ({process.returncode})')
                running.remove(process)
        time.sleep(0.05)
    return time.monotonic() - started


def total_steps(folder: Path) -> int:
    with (folder / 'episodes.csv').open(newline='') as f:
        return int(list(csv.DictReader(f))[-1]['total_steps'])


def measure(episodes: int, root: Path) -> dict:
    singles = [train_command((s,), episodes, 1, str(root / f'seed{s}')) for s in SEEDS]
    ways = {   # name -> (commands, at most this many at a time, torch threads)
        'one_after_another': (singles, 1, 1),
        'two_at_a_time': (singles, 2, 1),
        'population_1_thread': ([train_command(SEEDS, episodes, 1, str(root / 'seed{seed}'))],
                                1, 1),
        'population_2_threads': ([train_command(SEEDS, episodes, 2, str(root / 'seed{seed}'))],
                                 1, 2),
    }
    rows, alone = {}, None
    for name, (commands, jobs, threads) in ways.items():
        for folder in root.iterdir():   # every way starts from nothing
            shutil.rmtree(folder)
        wall = run_at_most(commands, jobs)
        flown = {s: total_steps(root / f'seed{s}') for s in SEEDS}
        alone = alone or flown
        # with 1 thread, the same work every way; 2 threads sum in another order (other floats,
        # other episodes), so that way is compared by its rate
        if threads == 1 and flown != alone:
            raise RuntimeError(f'{name}: the seeds flew other episodes than alone')
        rows[name] = {'wall_s': wall, 'steps': sum(flown.values()), 'torch_threads': threads}
        print(f'{name}: {wall:.1f} s', flush=True)
    return {'episodes_per_seed': episodes, 'seeds': list(SEEDS), 'rows': rows}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--episodes', type=int, default=8)
    parser.add_argument('--output', type=Path, default=HERE / 'results.json')
    args = parser.parse_args(argv)
    from machine import machine
    from report import store_section
    with tempfile.TemporaryDirectory() as tmp:
        result = measure(args.episodes, Path(tmp))
    store_section(args.output, 'population', {'machine': machine(), **result})
    return 0


if __name__ == '__main__':
    sys.exit(main())
