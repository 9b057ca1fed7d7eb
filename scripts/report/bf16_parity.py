# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Learning parity of bf16 training: the crowd's UA2-MDC members retrained with bf16 updates.

Reads results/runs/ua2mdc_alpha0.1_bf16_val_seed<S>/ (scripts/run_experiments.py's
BF16_PARITY: `train --precision bf16`, the validation settings of the fp32 runs) beside
results/runs/ua2mdc_alpha0.1_val_seed<S>/ (those fp32 runs): validations, training time, and
best.pt on the test episodes, whose crash rate should lie inside the fp32 run's 95 % interval.
"""

import json
from pathlib import Path
import re

from .common import percent
from .ros_validated import plot_curves, read_rows
from .stats import wilson_interval

FP32 = 'ua2mdc_alpha0.1_val_seed{seed}'
BF16 = 'ua2mdc_alpha0.1_bf16_val_seed{seed}'
SCENARIOS = ('variable', 'extreme')


def read_run(folder: Path) -> dict:
    """Return what a run has logged: episodes, validations, minutes trained, its test."""
    log = folder / 'train.log'
    text = log.read_text() if log.exists() else ''
    done = re.findall(r'train: done, (\d+) steps in ([\d.]+) min', text)   # the whole run's
    test = folder / 'evaluation_test.json'
    return {'episodes': len(read_rows(folder / 'episodes.csv')),
            'validations': read_rows(folder / 'validation.csv'),
            'minutes': float(done[-1][1]) if done else None,
            'steps_per_s': int(done[-1][0]) / float(done[-1][1]) / 60 if done else None,
            'test': json.loads(test.read_text()) if test.exists() else None}


def inside(bf16_part: dict, fp32_part: dict) -> bool:
    """Whether the bf16 crash rate lies inside the fp32 rate's 95 % Wilson interval."""
    low, high = wilson_interval(fp32_part['crashes'], fp32_part['episodes'])
    return low <= bf16_part['crashes'] / bf16_part['episodes'] <= high


def crash_cell(part: dict) -> str:
    rate = part['crashes'] / part['episodes']
    return (f"{percent(rate, wilson_interval(part['crashes'], part['episodes']))} "
            f"({part['crashes']}/{part['episodes']})")


def bf16_parity_section(results: Path, seeds=(3, 4)) -> list:
    """Return the section's lines (none before a bf16 run has begun)."""
    runs = results / 'runs'
    if not any((runs / BF16.format(seed=seed)).exists() for seed in seeds):
        return []
    lines = ['## bf16 training: learning parity', '',
             'UA2-MDC (cvar_alpha 0.1), seeds 3 and 4, trained again with `train --precision '
             "bf16` (the updates' matmuls in bfloat16 on a CPU with native bf16; weights, "
             'losses and decisions float32) and the validation settings of the fp32 runs. '
             'Test: best.pt on the test episodes (500 per scenario), crash rate with its 95 % '
             'Wilson interval; the goal is a bf16 rate inside the fp32 interval, per seed.', '',
             '| seed | precision | training episodes | validations | best validation (crashes '
             'of 50) | minutes (env steps/s) | test crashes, variable | test crashes, extreme '
             '| inside the fp32 interval |', '|---|---|---|---|---|---|---|---|---|']
    curves = {}
    for seed in seeds:
        pair = {'fp32': read_run(runs / FP32.format(seed=seed)),
                'bf16': read_run(runs / BF16.format(seed=seed))}
        for precision, run in pair.items():
            best = [v for v in run['validations'] if v['best'] == '1']
            best_cell = '-' if not best else (
                f"{int(best[-1]['variable_crashes']) + int(best[-1]['extreme_crashes'])} "
                f"(episode {best[-1]['episode']})")
            minutes = '-' if run['minutes'] is None else \
                f"{run['minutes']:.0f} ({run['steps_per_s']:.0f})"
            tests = ['-', '-'] if run['test'] is None else \
                [crash_cell(run['test'][s]) for s in SCENARIOS]
            verdict = '-'
            if precision == 'bf16' and run['test'] is not None and pair['fp32']['test']:
                verdict = ', '.join(
                    f"{s}: {'yes' if inside(run['test'][s], pair['fp32']['test'][s]) else 'no'}"
                    for s in SCENARIOS)
            state = '' if run['minutes'] is not None or precision == 'fp32' else ' (training)'
            lines.append(f"| {seed} | {precision}{state} | {run['episodes']} | "
                         f"{len(run['validations'])} | {best_cell} | {minutes} | {tests[0]} | "
                         f'{tests[1]} | {verdict} |')
        curves[seed] = {precision: run['validations'] for precision, run in pair.items()}
    plot_path = results / 'bf16_parity.png'
    plot_curves(curves, plot_path)
    return lines + ['', 'Minutes: the wall time of the whole run as `train` logs it, two runs '
                    'at a time on two cores; the fp32 and bf16 runs trained on different '
                    'machines, so only bench/RESULTS.md (section 2b, side by side on one CPU) '
                    'compares speed.', '',
                    f'![validations, fp32 and bf16]({plot_path.name})', '']
