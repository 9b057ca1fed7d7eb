# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Training curves, the per-seed traces, the ROS training run and the evaluation tables."""

from pathlib import Path
import re
from typing import Optional

import numpy as np

from run_experiments import SEEDS

from .common import (ALGORITHMS, evaluated, mean_std, PAPER, percent, rolling, ROWS, save_figure,
                     SCENARIOS, style_rate_axes, summary, training_crashes, TRAINING_EPISODES,
                     UA2MDC_AGENTS)
from .stats import spearman


LANDING = re.compile(
    r'landing (?P<episode>\d+): (?P<outcome>[A-Z_]+)(?P<success> \(success\))?, return '
    r'(?P<ret>-?[\d.]+), (?P<steps>\d+) steps, wind (?P<wind>-?[\d.]+), turbulence '
    r'(?P<turbulence>-?[\d.]+) \| mean CVaR (?P<cvar>\S+), epistemic (?P<epistemic>\S+), '
    r'aleatoric (?P<aleatoric>\S+)$')


def load_ros_training(path: Path):
    """Return the landings the monitor logged while training through ROS, in episode order."""
    if not path.exists():
        return None
    rows = []
    for line in path.read_text().splitlines():
        match = LANDING.search(line)
        if match:
            rows.append({'episode': int(match['episode']), 'outcome': match['outcome'].lower(),
                         'success': int(bool(match['success'])), 'return': float(match['ret']),
                         'steps': int(match['steps']), 'epistemic': float(match['epistemic'])})
    return sorted(rows, key=lambda r: r['episode']) or None


def ros_training_section(rows, in_process, path: Path) -> list:
    """
    Compare training through ROS with the in-process run.

    Success and crash rates per block of 100 episodes through ROS, beside the in-process
    UA2-MDC run over the same episodes, and a plot of both.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    runs = [('through ROS (sim_bridge + policy_node + trainer_node)', rows)]
    if in_process:
        runs.append(('in-process `train` (same algorithm and defaults)',
                     in_process[:len(rows)]))
    for label, run in runs:
        episodes = np.arange(1, len(run) + 1)
        crashed = np.array([r['outcome'] == 'crashed' for r in run], dtype=float)
        success = np.array([int(r['success']) for r in run], dtype=float)
        axes[0].plot(episodes, rolling(crashed), label=label)
        axes[1].plot(episodes, rolling(success), label=label)
    style_rate_axes(axes, [f'UA2-MDC {title}, last 100 episodes'
                           for title in ('collision rate', 'success rate')])
    save_figure(fig, path)
    lines = ['### Training through ROS (UA2-MDC, `scripts/train_ros.sh`)', '',
             f'{len(rows)} episodes from scratch through the three nodes as separate processes '
             '(lock-step sim_bridge, seed 0, Table I schedule; policy_node in explore mode; '
             'trainer_node at 1 update per transition shipping weights every 250 updates). '
             'Read from the monitor lines of `ros_training/train_ros.log`; the in-process '
             'columns are the first episodes of `runs/ua2mdc_seed0/episodes.csv`.', '',
             '| episodes | ROS: successes | ROS: crashes | ROS: mean return | '
             'ROS: mean epistemic spread | in-process: successes | in-process: crashes |',
             '|---|---|---|---|---|---|---|']
    for start in range(0, len(rows), 100):
        block = rows[start:start + 100]
        reference = (in_process or [])[start:start + len(block)]
        cells = [f'{start + 1}-{start + len(block)}',
                 str(sum(r['success'] for r in block)),
                 str(sum(r['outcome'] == 'crashed' for r in block)),
                 f"{np.mean([r['return'] for r in block]):.0f}",
                 f"{np.mean([r['epistemic'] for r in block]):.2f}",
                 str(sum(int(r['success']) for r in reference)) if reference else '-',
                 str(sum(r['outcome'] == 'crashed' for r in reference)) if reference else '-']
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines + ['', f'![training through ROS]({path.name})', '']


def plot_learning_curves(runs: dict, path: Path) -> None:
    """
    Return the paper's Fig. 1 over seeds.

    Crash and success rates over the last 100 training episodes, mean over the finished seeds with
    a band from the lowest to the highest seed.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for prefix, label in ALGORITHMS:
        curves = {'crash': [], 'success': []}
        for seed in SEEDS:
            run = runs.get(f'{prefix}_seed{seed}')
            if not run or not run['finished']:
                continue
            rows = run['rows'][:TRAINING_EPISODES]
            curves['crash'].append(rolling(np.array([r['outcome'] == 'crashed' for r in rows],
                                                    dtype=float)))
            curves['success'].append(rolling(np.array([int(r['success']) for r in rows],
                                                      dtype=float)))
        if not curves['crash']:
            continue
        episodes = np.arange(1, TRAINING_EPISODES + 1)
        for ax, key in zip(axes, ('crash', 'success')):
            stack = np.stack(curves[key])
            line, = ax.plot(episodes, stack.mean(axis=0),
                            label=f'{label} ({len(stack)} seeds)')
            ax.fill_between(episodes, stack.min(axis=0), stack.max(axis=0),
                            color=line.get_color(), alpha=0.2)
    style_rate_axes(axes, [f'{title}, last 100 training episodes (mean, band: min-max over '
                           'seeds)' for title in ('Crash rate', 'Success rate')])
    save_figure(fig, path)


# a seed has learned to land once its running crash rate (last 100 episodes) falls below this
LEARNED_CRASH_RATE = 0.2


def learned_to_land(crashed: np.ndarray) -> Optional[int]:
    """
    Return the first episode (from 1) after which every full 100-episode window is below the bar.

    None: the last window is still at or above LEARNED_CRASH_RATE.
    """
    windows = rolling(crashed)[99:]           # windows ending at episodes 100, 101, ...
    above = np.flatnonzero(windows >= LEARNED_CRASH_RATE)
    if not above.size:
        return 100
    if above[-1] == windows.size - 1:
        return None
    return 101 + int(above[-1])              # the episode after the last window above the bar


MIN_RUNS_FOR_CORRELATION = 4


def seed_traces(runs: dict, path: Path) -> list:
    """
    Per UA2-MDC seed: running crash rate and epistemic spread over training, table and plot.

    The why behind the spread over seeds: when each seed learned to land, and how much its
    critics disagreed while it did.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    found = [(label, seed, runs[f'{prefix}_seed{seed}'])
             for label, prefix in UA2MDC_AGENTS for seed in SEEDS
             if runs.get(f'{prefix}_seed{seed}', {}).get('finished')]
    if not found:
        return []
    lines = ["### Per seed: crashes and the critics' disagreement over training (UA2-MDC)", '',
             f'Learned to land: the first training episode after which the crash rate of the '
             f'last 100 episodes stays below {LEARNED_CRASH_RATE:.0%}. Epistemic spread: the '
             "episode's mean std of CVaR across critics, averaged over the episodes named.", '',
             '| agent | seed | learned to land | crashes in training | crashes, episodes 901-1000 '
             '| epistemic spread, episodes 1-300 | 701-1000 | evaluation crashes, variable / '
             'extreme (of 500 each) |', '|---|---|---|---|---|---|---|---|']
    measures = []   # (crashes in training, in 901-1000, late spread, evaluation crashes)
    fig, (crash_axes, spread_axes) = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    episodes = np.arange(1, TRAINING_EPISODES + 1)
    for label, seed, run in found:
        rows = run['rows'][:TRAINING_EPISODES]
        crashed = np.array([r['outcome'] == 'crashed' for r in rows], dtype=float)
        spread = np.array([float(r['epistemic_std']) for r in rows])
        learned = learned_to_land(crashed)
        evaluation = run['evaluations'].get('evaluation.json')
        crashes = None if evaluation is None else [evaluation[scenario]['crashes']
                                                   for scenario, _ in SCENARIOS]
        training = (int(crashed.sum()), int(crashed[900:].sum()), spread[700:].mean())
        lines.append(f"| {label} | {seed} | {'-' if learned is None else learned} | "
                     f'{training[0]} | {training[1]} | '
                     f'{spread[:300].mean():.2f} | {training[2]:.2f} | '
                     f"{'-' if crashes is None else ' / '.join(map(str, crashes))} |")
        if crashes is not None:
            measures.append((*training, sum(crashes)))
        style = '-' if label == 'alpha 0.25' else '--'
        line, = crash_axes.plot(episodes[:len(rows)], rolling(crashed), style,
                                label=f'{label}, seed {seed}')
        spread_axes.plot(episodes[:len(rows)], rolling(spread), style, color=line.get_color(),
                         label=f'{label}, seed {seed}')
    style_rate_axes([crash_axes], ['Crash rate, last 100 training episodes'])
    spread_axes.set_title('Epistemic spread (std of CVaR across critics), last 100 episodes',
                          fontsize=9)
    spread_axes.set_xlabel('training episode')
    spread_axes.grid(alpha=0.3)
    spread_axes.legend(fontsize=8)
    save_figure(fig, path)
    if len(measures) >= MIN_RUNS_FOR_CORRELATION:
        columns = np.array(measures, dtype=float).T
        rho = [spearman(column, columns[3]) for column in columns[:3]]
        rho = ['-' if r is None else f'{r:.2f}' for r in rho]
        lines += ['', f'Across the {len(measures)} evaluated runs above, '
                  "Spearman's rank correlation with evaluation crashes (both scenarios summed): "
                  f'crashes in training {rho[0]}, crashes in episodes 901-1000 {rho[1]}, '
                  f'epistemic spread in episodes 701-1000 {rho[2]}.']
    return lines + ['', f'![crashes and epistemic spread per seed]({path.name})', '']


def evaluation_tables(runs: dict) -> list:
    lines = []
    for scenario, title in SCENARIOS:
        lines += [f'### {title}', '',
                  '| | seeds | rewards | steps | crash rate | success rate | paper: rewards, '
                  'steps, crashes, successes (of 100) |', '|---|---|---|---|---|---|---|']
        for key, label, prefix, file in ROWS:
            found = evaluated(runs, prefix, file)
            paper = PAPER[scenario].get(key)
            paper_cells = ', '.join(map(str, paper)) if paper else '-'
            if not found:
                lines.append(f'| {label} | 0 | - | - | - | - | {paper_cells} |')
                continue
            s = summary(found, scenario)
            lines.append(
                f"| {label} | {s['seeds']} ({s['episodes']:,} episodes) | "
                f"{mean_std(s['rewards'], s['rewards_std'])} | "
                f"{mean_std(s['steps'], s['steps_std'])} | "
                f"{percent(s['crash_rate'], s['crash_interval'])} | "
                f"{percent(s['success_rate'], s['success_interval'])} | {paper_cells} |")
        lines += ['']
    lines += ['Per seed (rewards, steps, crashes and successes of 500 + 500 episodes):', '',
              '| | seed | variable: rewards | steps | crashes | successes | extreme: rewards | '
              'steps | crashes | successes |', '|---|---|---|---|---|---|---|---|---|---|']
    for key, label, prefix, file in ROWS:
        for seed, evaluation in evaluated(runs, prefix, file):
            cells = []
            for scenario, _ in SCENARIOS:
                e = evaluation[scenario]
                cells += [f"{e['rewards']:.0f}", f"{e['steps']:.0f}", str(e['crashes']),
                          f"{e['successes']} / {e['episodes']}"]
            lines.append(f'| {label} | {seed} | ' + ' | '.join(cells) + ' |')
    return lines + ['']


def training_table(runs: dict) -> list:
    """Training-time safety (the paper's Fig. 1 claim) and the state of every run."""
    lines = ['### Training (1000 episodes each, Table I schedule)', '',
             '| | finished seeds | crashes in training: mean +- std over seeds | successes '
             'in training | env steps | in progress |', '|---|---|---|---|---|---|']
    for prefix, label in ALGORITHMS:
        finished = [runs[f'{prefix}_seed{s}'] for s in SEEDS
                    if runs.get(f'{prefix}_seed{s}', {}).get('finished')]
        running = [f'seed {s} (episode {len(runs[f"{prefix}_seed{s}"]["rows"])})'
                   for s in SEEDS if f'{prefix}_seed{s}' in runs and
                   not runs[f'{prefix}_seed{s}']['finished']]
        crashes = np.array([training_crashes(run) for run in finished], dtype=float)
        successes = np.array([sum(int(r['success']) for r in run['rows'][:TRAINING_EPISODES])
                              for run in finished], dtype=float)
        steps = np.array([int(run['rows'][TRAINING_EPISODES - 1]['total_steps'])
                          for run in finished], dtype=float)
        std = (lambda v: float(v.std(ddof=1)) if len(v) > 1 else float('nan'))
        lines.append(
            f'| {label} | {len(finished)} | '
            f"{mean_std(crashes.mean() if len(crashes) else float('nan'), std(crashes))} | "
            f"{mean_std(successes.mean() if len(successes) else float('nan'), std(successes))}"
            f" | {mean_std(steps.mean() if len(steps) else float('nan'), std(steps))} | "
            f"{', '.join(running) or '-'} |")
    return lines + ['']
