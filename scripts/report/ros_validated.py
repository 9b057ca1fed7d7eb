# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Validation through ROS: the lander trained through the nodes, beside the same seeds in-process.

Reads results/ros_validated/seed<S>/ and seed<S>_bf16/ (setup.log, validation.csv,
evaluation_test.json; written by scripts/train_ros_validated.sh and `evaluate`) and the in-process
validated runs of the same recipe and precision, results/runs/ua2mdc_alpha0.1_val_seed<S>/ and
ua2mdc_alpha0.1_bf16_val_seed<S>/.
"""

import csv
import json
from pathlib import Path
import re

from .common import percent, save_figure
from .stats import wilson_interval

# a ROS run's folder, seed<S> (fp32) or seed<S>_bf16, and the in-process run of its precision
ROS_RUN = re.compile(r'seed(\d+)(?:_(bf16))?')
IN_PROCESS = {'fp32': 'ua2mdc_alpha0.1_val_seed{seed}',
              'bf16': 'ua2mdc_alpha0.1_bf16_val_seed{seed}'}
SCENARIOS = ('variable', 'extreme')


def read_rows(path: Path) -> list:
    if not path.exists():
        return []
    with path.open(newline='') as f:
        return list(csv.DictReader(f))


def test_cell(evaluation: dict, scenario: str) -> str:
    """Return the test crash rate of one scenario, with its 95 % Wilson interval."""
    part = evaluation[scenario]
    rate = percent(part['crashes'] / part['episodes'],
                   wilson_interval(part['crashes'], part['episodes']))
    return f"{rate} ({part['crashes']}/{part['episodes']})"


def ros_run(folder: Path) -> dict:
    """Return what a ROS run has logged so far: training episodes, validations, its test."""
    log = folder / 'setup.log'
    text = log.read_text() if log.exists() else ''
    test = folder / 'evaluation_test.json'
    return {'episodes': len(re.findall(r'\.monitor\]: landing ', text)),
            'stops': [int(n) for n in re.findall(r'stopped after (\d+) training episodes', text)],
            'done': '#' in text and text.rstrip().endswith('done'),
            'validations': read_rows(folder / 'validation.csv'),
            'test': json.loads(test.read_text()) if test.exists() else None}


def ros_validated_section(results: Path) -> list:
    """Return the section's lines: each seed's run through ROS beside its in-process run."""
    folders = sorted((((int(m[1]), m[2] or 'fp32'), folder)
                      for folder in (results / 'ros_validated').glob('seed*')
                      if (m := ROS_RUN.fullmatch(folder.name))),
                     key=lambda run: (run[0][0], run[0][1] != 'fp32'))   # fp32 first
    if not folders:
        return []
    lines = ['## Validation through ROS', '',
             'UA2-MDC (cvar_alpha 0.1) trained through the nodes of the train setup, one run per '
             'seed (`scripts/train_ros_validated.sh SEED`): the trainer asks the vehicle for 50 '
             'validation episodes every 50 training episodes, the episodes `train '
             '--validate-every` flies, and keeps best.pt by the same rule, until safe or 1000 '
             'training episodes. Beside each, the in-process validated run of the same seed, '
             'recipe and precision (fp32, or bf16 where the row says so). Test: best.pt on the '
             'test episodes (seeds 9000 / 9001, 500 each), crash rate with its 95 % Wilson '
             'interval. The runs through ROS keep best.pt and final.pt out of git (the history '
             'budget has no room for them); their test evaluations are committed. The command '
             'is `train_ros_validated.sh SEED bf16` for the bf16 rows.',
             '',
             '| seed | run | training episodes | validations | best validation (crashes of 50) '
             '| test crashes, variable | test crashes, extreme |', '|---|---|---|---|---|---|---|']
    missing, curves = [], {}
    for (seed, precision), folder in folders:
        ros = ros_run(folder)
        local_folder = results / 'runs' / IN_PROCESS[precision].format(seed=seed)
        local_test = local_folder / 'evaluation_test.json'
        local = {'episodes': len(read_rows(local_folder / 'episodes.csv')),
                 'validations': read_rows(local_folder / 'validation.csv'),
                 'test': json.loads(local_test.read_text()) if local_test.exists() else None}
        label = '' if precision == 'fp32' else f', {precision}'
        for name, run in ((f'through ROS{label}' + ('' if ros['done'] else ' (training)'), ros),
                          (f'in-process{label}', local)):
            best = [v for v in run['validations'] if v['best'] == '1']
            best_cell = '-' if not best else (
                f"{int(best[-1]['variable_crashes']) + int(best[-1]['extreme_crashes'])} "
                f"(episode {best[-1]['episode']})")
            tests = ['-', '-'] if run['test'] is None else \
                [test_cell(run['test'], s) for s in SCENARIOS]
            lines.append(f"| {seed} | {name} | {run['episodes']} | {len(run['validations'])} | "
                         f'{best_cell} | {tests[0]} | {tests[1]} |')
        missing += [f'seed {seed}{label} after training episode {episode} ({why})'
                    for episode, why in validation_gaps(ros, local)]
        curves.setdefault(seed, {}).update({f'through ROS{label}': ros['validations'],
                                            f'in-process{label}': local['validations']})
    lines += ['', 'Both validate on the same episodes (a test checks that a validation through '
              'ROS is, episode for episode, the in-process one of the same weights); the '
              "weights differ, as three processes cannot replay one process's random streams."]
    if missing:
        lines[-1] += (' Validations the in-process run has and the run through ROS lacks, '
                      f"between the rows it wrote: {'; '.join(missing)}.")
    plot_path = results / 'ros_validated.png'
    plot_curves(curves, plot_path)
    return lines + ['', f'![validations through ROS and in-process]({plot_path.name})', '']


def plot_curves(curves: dict, path: Path) -> None:
    """Plot each seed's validations (crashes, successes of 50) through ROS and in-process."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(curves), figsize=(4.2 * len(curves), 5.6), sharex=True,
                             sharey='row', squeeze=False)
    for column, (seed, runs) in enumerate(sorted(curves.items())):
        for name, rows in runs.items():
            episodes = [int(r['episode']) for r in rows]
            for row, count in enumerate(('crashes', 'successes')):
                axes[row][column].plot(episodes, [int(r[f'variable_{count}']) +
                                                  int(r[f'extreme_{count}']) for r in rows],
                                       marker='.', label=name)
        axes[0][column].set_title(f'seed {seed}', fontsize=9)
        axes[1][column].set_xlabel('training episode')
    for row, count in enumerate(('crashes', 'successes')):
        axes[row][0].set_ylabel(f'validation {count} (of 50)')
        for ax in axes[row]:
            ax.grid(alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=7)
    save_figure(fig, path)


def validation_gaps(ros: dict, local: dict, every: int = 50) -> list:
    """
    -> [(training episode, why)] of in-process validations the ROS run has no row of.

    Only after the ROS run's first row, and up to its last one while it trains (later ones
    may be in the air); why: the stop of the run within `every` episodes after it (which cut it
    short), or the run's end, if either explains it.
    """
    flown = {int(v['episode']) for v in ros['validations']}
    if not flown:
        return []
    last = ros['episodes'] if ros.get('done') else max(flown)
    gaps = []
    for episode in sorted(int(v['episode']) for v in local['validations']):
        if min(flown) < episode <= last and episode not in flown:
            stops = [n for n in ros['stops'] if episode <= n < episode + every]
            gaps.append((episode, f'the run was stopped after {stops[0]} training episodes'
                         if stops else 'asked after the last training episode; the vehicle '
                         'of this run stopped first (one now awaits the word)'
                         if episode == ros.get('episodes') else
                         'no stop of the run explains it'))
    return gaps
