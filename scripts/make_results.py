# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Regenerate results/README.md's tables and plots from the logs.

Regenerate results/README.md's tables and plots from the committed logs of
results/runs/<name>/ (episodes.csv, config.json, evaluation.json and, for UA2-MDC,
evaluation_actor.json: see scripts/run_experiments.py) and results/ros_training/train_ros.log.

    python scripts/make_results.py

Statistics over seeds (issue: one seed is an anecdote):
- crash and success rates pool every evaluation episode of every seed of an algorithm, as a
  proportion with its 95 % Wilson score interval;
- rewards and steps: the mean over seeds of each seed's mean, +- the std over seeds;
- training-time crashes (over the 1000 training episodes): mean +- std over finished seeds.
Only runs that finished (1000 episodes; evaluated, for the tables) are counted, and each table
says how many seeds it holds. The hand-written discussion in results/notes.md is appended.
"""

import argparse
import csv
import json
import math
from pathlib import Path
import re
import sys
from typing import Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the plan whose runs this reports
from run_experiments import (ALPHA_SEEDS, ALPHA_SWEEP, risk_evaluation, RISK_LEVELS,  # noqa: E402
                             SEEDS, VALIDATED_METHODS)
from select_policy import score as selection_score  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / 'results'
TRAINING_EPISODES = 1000
# (row key, label, run-name prefix, evaluation file)
ROWS = (('ua2mdc', 'UA2-MDC (alpha = 0.25), deployment rule', 'ua2mdc', 'evaluation.json'),
        ('ua2mdc_actor', 'UA2-MDC (alpha = 0.25), noise-free actor alone', 'ua2mdc',
         'evaluation_actor.json'),
        ('td3', 'TD3', 'td3', 'evaluation.json'),
        ('ddpg', 'DDPG', 'ddpg', 'evaluation.json'),
        ('sb3_td3', 'Stable-Baselines3 TD3 (public peer, our TD3 settings)', 'sb3_td3',
         'evaluation.json'))
ALGORITHMS = (('ua2mdc', 'UA2-MDC (alpha = 0.25)'), ('td3', 'TD3'), ('ddpg', 'DDPG'),
              ('sb3_td3', 'SB3 TD3 (peer)'))
# the fixed-alpha runs of each CVaR level: (alpha, run name prefix)
ALPHA_RUNS = tuple(sorted([('0.25', 'ua2mdc')] + [(a, f'ua2mdc_alpha{a}') for a in ALPHA_SWEEP],
                          key=lambda run: float(run[0])))
# Tables III and IV of the paper: rewards, steps, crashes and successes of 100 episodes
PAPER = {
    'variable': {'ua2mdc': (232, 318, 0, 83), 'ddpg': (206, 518, 3, 74), 'td3': (248, 349, 8, 90)},
    'extreme': {'ua2mdc': (214, 307, 0, 78), 'ddpg': (171, 616, 5, 57), 'td3': (190, 437, 8, 73)},
}
SCENARIOS = (('variable', 'Table III: variable landing conditions (Table I schedule)'),
             ('extreme', 'Table IV: extreme landing conditions, wind 20 / turbulence 2'))
Z_95 = 1.959963984540054


def wilson_interval(count: int, n: int, z: float = Z_95):
    """Return the Wilson score interval of the proportion count / n (Newcombe 1998, method 3)."""
    if n == 0:
        return (float('nan'), float('nan'))
    p = count / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def load_run(folder: Path):
    """Return a run folder -> {'rows', 'config', 'evaluations': {file name: dict}} or None."""
    if not (folder / 'episodes.csv').exists():
        return None
    rows = list(csv.DictReader((folder / 'episodes.csv').open()))
    evaluations = {}
    for path in sorted(folder.glob('evaluation*.json')):   # see run_experiments.evaluations
        evaluations[path.name] = json.loads(path.read_text())
    return {'rows': rows, 'config': json.loads((folder / 'config.json').read_text()),
            'evaluations': evaluations, 'finished': len(rows) >= TRAINING_EPISODES}


def load_runs(runs_dir: Path) -> dict:
    """{run name: run} for every run folder that has an episodes.csv."""
    found = {}
    for folder in sorted(runs_dir.glob('*_seed*')):
        run = load_run(folder)
        if run is not None:
            found[folder.name] = run
    return found


def evaluated(runs: dict, prefix: str, file: str, seeds=SEEDS) -> list:
    """[(seed, evaluation)] of the finished runs <prefix>_seed<k> that have `file`."""
    out = []
    for seed in seeds:
        run = runs.get(f'{prefix}_seed{seed}')
        if run and run['finished'] and file in run['evaluations']:
            out.append((seed, run['evaluations'][file]))
    return out


def summary(evaluations: list, scenario: str) -> dict:
    """Pooled rates with intervals, and means +- std over seeds, of one scenario."""
    parts = [e[scenario] for _, e in evaluations]
    n = sum(p['episodes'] for p in parts)
    crashes = sum(p['crashes'] for p in parts)
    successes = sum(p['successes'] for p in parts)
    rewards = np.array([p['rewards'] for p in parts], dtype=float)
    steps = np.array([p['steps'] for p in parts], dtype=float)

    def spread(values):
        return float(values.std(ddof=1)) if len(values) > 1 else float('nan')
    return {'seeds': len(parts), 'episodes': n, 'crashes': crashes, 'successes': successes,
            'crash_rate': crashes / n if n else float('nan'),
            'crash_interval': wilson_interval(crashes, n),
            'success_rate': successes / n if n else float('nan'),
            'success_interval': wilson_interval(successes, n),
            'rewards': float(rewards.mean()) if n else float('nan'),
            'rewards_std': spread(rewards),
            'steps': float(steps.mean()) if n else float('nan'), 'steps_std': spread(steps)}


def percent(rate, interval) -> str:
    if math.isnan(rate):
        return '-'
    return f'{100 * rate:.1f} % [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]'


def mean_std(mean, std, digits=0) -> str:
    if math.isnan(mean):
        return '-'
    return f'{mean:.{digits}f}' + ('' if math.isnan(std) else f' +- {std:.{digits}f}')


def training_crashes(run: dict) -> int:
    """Return how many of a run's 1000 training episodes crashed."""
    return sum(r['outcome'] == 'crashed' for r in run['rows'][:TRAINING_EPISODES])


def rolling(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Mean over the last `window` episodes (fewer at the start)."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def style_rate_axes(axes, titles) -> None:
    """Axes of rates over training episodes: titles, [0, 1], grid, legend."""
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 1)
        ax.set_xlabel('training episode')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)


def save_figure(fig, path: Path) -> None:
    """Write a figure of these results (tight layout, 110 dpi) and free it."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# one line of the monitor's log per landing (ua2mdc_ros/nodes/monitor_node.py)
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


# the UA2-MDC agents traced per seed and shielded: (label, run prefix)
UA2MDC_AGENTS = (('alpha 0.25', 'ua2mdc'), ('risk-conditioned', 'ua2mdc_risk'))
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


def average_ranks(values) -> np.ndarray:
    """Rank the values from 1, giving tied values the mean of the ranks they span."""
    values = np.asarray(values, dtype=float)
    order = np.argsort(values, kind='stable')
    ranks = np.empty(values.size)
    ranks[order] = np.arange(1, values.size + 1)
    for value in np.unique(values):
        tied = values == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def spearman(x, y) -> Optional[float]:
    """Return Spearman's rank correlation: Pearson's on the average ranks (None: a constant)."""
    x, y = average_ranks(x), average_ranks(y)
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


# what a seed's training says of its evaluation needs a few seeds to say it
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


def rate_cells(found: list) -> list:
    """Return the crash and success rates with intervals, variable then extreme wind."""
    cells = []
    for scenario in ('variable', 'extreme'):
        s = summary(found, scenario)
        cells += [percent(s['crash_rate'], s['crash_interval']),
                  percent(s['success_rate'], s['success_interval'])]
    return cells


def alpha_sweep(runs: dict, path: Path) -> list:
    """Plot the paper's Fig. 2: crash rate per CVaR level, pooled over seeds 0-1."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    lines = [f"### CVaR level (the paper's Fig. 2), seeds {ALPHA_SEEDS[0]}-{ALPHA_SEEDS[-1]}",
             '', '| alpha | seeds | variable: crash rate | variable: success rate | '
             'extreme: crash rate | extreme: success rate |', '|---|---|---|---|---|---|']
    points = {'variable': [], 'extreme': []}
    seed_rows = ['', '| alpha | seed | evaluation crashes, variable / extreme (of 500 each) | '
                 'crashes in training |', '|---|---|---|---|']
    for alpha, prefix in ALPHA_RUNS:
        found = evaluated(runs, prefix, 'evaluation.json', ALPHA_SEEDS)
        if not found:
            lines.append(f'| {alpha} | 0 | - | - | - | - |')
            continue
        for scenario in ('variable', 'extreme'):
            s = summary(found, scenario)
            points[scenario].append((float(alpha), s['crash_rate'], *s['crash_interval']))
        lines.append(f'| {alpha} | {len(found)} | ' + ' | '.join(rate_cells(found)) + ' |')
        for seed, evaluation in found:
            crashes = ' / '.join(str(evaluation[scenario]['crashes']) for scenario, _ in SCENARIOS)
            seed_rows.append(f'| {alpha} | {seed} | {crashes} | '
                             f"{training_crashes(runs[f'{prefix}_seed{seed}'])} |")
    lines += seed_rows
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for scenario, marker in (('variable', 'o'), ('extreme', 's')):
        if points[scenario]:
            x, rate, low, high = map(np.array, zip(*points[scenario]))
            ax.errorbar(x, rate, yerr=[rate - low, high - rate], marker=marker, capsize=3,
                        label=scenario)
    ax.set_xlabel('CVaR alpha (training and decisions)')
    ax.set_ylabel('crash rate (95 % Wilson interval)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return lines + ['', f'![crash rate per alpha]({path.name})', '']


# the risk dial: (alpha, the risk-conditioned agent's evaluation there, fixed-alpha runs or None)
RISK_DIAL = tuple((alpha, risk_evaluation(alpha), dict(ALPHA_RUNS).get(alpha))
                  for alpha in sorted(('0.25', *RISK_LEVELS), key=float))
# the shield's goal: (crash rate at most, success rate at least) per scenario
SHIELD_GOAL = {'variable': (0.005, 0.95), 'extreme': (0.01, 0.86)}
# the shipped policy's goal on the test episodes: (crash rate at most, success rate at least)
TEST_GOAL = {'variable': (0.005, 0.95), 'extreme': (0.01, 0.90)}


def dial_crashes(runs: dict, seeds) -> Optional[dict]:
    """{scenario: crashes at each alpha of RISK_DIAL, summed over seeds}; None if one is unrun."""
    found = [evaluated(runs, 'ua2mdc_risk', file, seeds) for _, file, _ in RISK_DIAL]
    if not all(len(f) == len(seeds) for f in found):
        return None
    return {scenario: [sum(e[scenario]['crashes'] for _, e in f) for f in found]
            for scenario in ('variable', 'extreme')}


def dial_rises(crashes: dict) -> list:
    """Return the dial's steps where the lower alpha crashes more: (scenario, alphas, crashes)."""
    alphas = [alpha for alpha, _, _ in RISK_DIAL]
    return [(scenario, f'{alphas[i + 1]} -> {alphas[i]}', f'{c[i + 1]} -> {c[i]}')
            for scenario, c in crashes.items() for i in range(len(c) - 1) if c[i] > c[i + 1]]


def dial_summary(runs: dict) -> str:
    """Whether lower alpha gives no more crashes, per seed and pooled over the seeds."""
    per_seed = {seed: dial_crashes(runs, (seed,)) for seed in SEEDS}
    seeds = tuple(seed for seed, crashes in per_seed.items() if crashes is not None)
    if not seeds:
        return 'No risk-conditioned seed is evaluated at every alpha yet.'
    rises = {seed: dial_rises(per_seed[seed]) for seed in seeds}
    text = ('Lower alpha, no more crashes (both scenarios, at every step of the dial): '
            f'{sum(not r for r in rises.values())} of {len(seeds)} evaluated seeds')
    where = [f'seed {seed}, {scenario}, alpha {step}: {counts} crashes'
             for seed, found in rises.items() for scenario, step, counts in found]
    text += f" (where not: {'; '.join(where)})." if where else '.'
    pooled = dial_rises(dial_crashes(runs, seeds))
    text += (f' Pooled over {len(seeds)} seeds: ' + (
        'no more crashes at every step in both scenarios.' if not pooled else
        'more crashes at ' + '; '.join(f'{scenario}, alpha {step} ({counts} crashes)'
                                       for scenario, step, counts in pooled) + '.'))
    return text


def goal_verdict(crash_rate: float, success_rate: float, most_crashes: float,
                 least_successes: float) -> str:
    """Return 'met', or by how many percentage points each part of the goal is missed."""
    misses = []
    if crash_rate > most_crashes:
        misses.append(f'crashes {100 * (crash_rate - most_crashes):.1f} points above '
                      f'{most_crashes:.1%}')
    if success_rate < least_successes:
        misses.append(f'successes {100 * (least_successes - success_rate):.1f} points below '
                      f'{least_successes:.0%}')
    return 'missed: ' + ', '.join(misses) if misses else 'met'


def sign_test(avoided: int, added: int) -> float:
    """Exact two-sided sign test: P(a split of the discordant episodes this uneven | p = 1/2)."""
    n = avoided + added
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(avoided, added) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def crash_changes(before: list, after: list) -> tuple:
    """(avoided, added): of the same seeded episodes, crashed before and not after, and back."""
    avoided = sum(b['outcome'] == 'crashed' and a['outcome'] != 'crashed'
                  for b, a in zip(before, after))
    added = sum(b['outcome'] != 'crashed' and a['outcome'] == 'crashed'
                for b, a in zip(before, after))
    return avoided, added


def changes_cell(avoided: int, added: int) -> str:
    return f'{avoided} / {added} (p = {sign_test(avoided, added):.2g})'


def decisions_shielded(episodes: list) -> float:
    """Return the fraction of the episodes' decisions that the shield made."""
    steps = sum(e['steps'] for e in episodes)
    shielded = sum(e.get('shield_fraction', 0.0) * e['steps'] for e in episodes)
    return shielded / steps if steps else 0.0


SHIELD_SCENARIOS = ('variable', 'extreme', 'heavy')


def unshielded_file(scenario: str) -> str:
    """Return the evaluation file with the shield off that holds `scenario`'s episodes."""
    return 'evaluation_heavy.json' if scenario == 'heavy' else 'evaluation.json'


def shield_pairs(runs: dict, prefix: str, scenario: str) -> list:
    """
    [(seed, off, on)]: a seed's episodes of `scenario` with the shield off and on.

    Only where both evaluations flew every episode of the same evaluation seed: evaluate seeds
    each episode on its own, so episode i off and episode i on start alike, and the shield's
    effect is read episode by episode.
    """
    shielded = dict(evaluated(runs, prefix, 'evaluation_shield.json'))
    pairs = []
    for seed, off in evaluated(runs, prefix, unshielded_file(scenario)):
        on = shielded.get(seed)
        evaluation_seed = off.get('evaluation_seeds', {}).get(scenario)
        if on is None or evaluation_seed is None or \
                evaluation_seed != on.get('evaluation_seeds', {}).get(scenario):
            continue
        off_episodes = off.get('episodes', {}).get(scenario) or []
        on_episodes = on.get('episodes', {}).get(scenario) or []
        if off_episodes and len(off_episodes) == len(on_episodes):
            pairs.append((seed, off_episodes, on_episodes))
    return pairs


def shield_row(scenario: str, agent: str, shield: str, found: list, pairs: list) -> str:
    """One row of the shield's table: rates over the seeds found, and the goal met or missed."""
    s = summary(found, scenario)
    episodes = [e.get('episodes', {}).get(scenario) for _, e in found]
    fraction = decisions_shielded([x for part in episodes for x in part]) if all(episodes) \
        else np.mean([e[scenario].get('shield_fraction', 0.0) for _, e in found])
    goal = SHIELD_GOAL.get(scenario)
    met = '-' if goal is None else goal_verdict(s['crash_rate'], s['success_rate'], *goal)
    changes = '-'
    if shield == 'on' and pairs:
        avoided, added = np.sum([crash_changes(off, on) for _, off, on in pairs], axis=0)
        changes = f'{changes_cell(int(avoided), int(added))}, {len(pairs)} seeds'
    return (f'| {scenario} | {agent} | {shield} | {len(found)} | '
            f"{percent(s['crash_rate'], s['crash_interval'])} | "
            f"{percent(s['success_rate'], s['success_interval'])} | {fraction:.1%} | "
            f'{changes} | {met} |')


def shield_per_seed(runs: dict) -> list:
    """Per seed and scenario: crashes and successes with the shield off -> on, paired."""
    lines = ['', 'Per seed, the same seeded episodes with the shield off and on (crashes '
             'avoided / added: crashed off and not on, and the reverse, with an exact '
             'two-sided sign test):', '',
             '| agent | seed | scenario | crashes, off -> on | successes, off -> on | '
             'decisions shielded | crashes avoided / added (sign test p) |',
             '|---|---|---|---|---|---|---|']
    for agent, prefix in UA2MDC_AGENTS:
        for scenario in SHIELD_SCENARIOS:
            for seed, off, on in shield_pairs(runs, prefix, scenario):
                crashes = [sum(e['outcome'] == 'crashed' for e in eps) for eps in (off, on)]
                successes = [sum(bool(e['success']) for e in eps) for eps in (off, on)]
                lines.append(f'| {agent} | {seed} | {scenario} | {crashes[0]} -> {crashes[1]} '
                             f'of {len(on)} | {successes[0]} -> {successes[1]} | '
                             f'{decisions_shielded(on):.1%} | '
                             f'{changes_cell(*crash_changes(off, on))} |')
    return lines


def safety_sections(runs: dict, path: Path) -> list:
    """Tabulate the risk dial and the uncertainty shield over seeds, and plot both."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    lines = ['### The risk dial: one risk-conditioned agent per seed, evaluated at each alpha', '',
             'Risk-conditioned UA2-MDC (`train --risk-conditioned`), seeds 0-4, against the '
             'fixed-alpha runs of the same alpha (seeds 0-1; 0.25: seeds 0-4).', '',
             '| alpha | agent | seeds | variable: crash rate | variable: success rate | '
             'extreme: crash rate | extreme: success rate |', '|---|---|---|---|---|---|---|']
    points = {'risk-conditioned': [], 'fixed alpha': []}
    for alpha, file, fixed in RISK_DIAL:
        for label, found in (('risk-conditioned', evaluated(runs, 'ua2mdc_risk', file)),
                             ('fixed alpha', evaluated(runs, fixed, 'evaluation.json')
                              if fixed else [])):
            if not found:
                continue
            points[label].append((float(alpha), summary(found, 'extreme')['crash_rate']))
            lines.append(f'| {alpha} | {label} | {len(found)} | ' + ' | '.join(rate_cells(found))
                         + ' |')
    lines += ['', dial_summary(runs), '']
    lines += ['### The uncertainty shield, off and on (UA2-MDC, seeds 0-4)', '',
              'The fixed-alpha agent (0.25) re-ranks its candidates when shielded; the '
              "risk-conditioned agent's actor also proposes them at the shield's alpha.", '',
              '| scenario | agent | shield | seeds | crash rate | success rate | '
              'decisions shielded | crashes avoided / added, paired (sign test p) | goal |',
              '|---|---|---|---|---|---|---|---|---|']
    bars = []
    for scenario in SHIELD_SCENARIOS:
        for agent, prefix in UA2MDC_AGENTS:
            pairs = shield_pairs(runs, prefix, scenario)
            for shield, file in (('off', unshielded_file(scenario)),
                                 ('on', 'evaluation_shield.json')):
                found = [(seed, e) for seed, e in evaluated(runs, prefix, file)
                         if scenario in e and e[scenario]['episodes']]
                if found:
                    lines.append(shield_row(scenario, agent, shield, found, pairs))
                    s = summary(found, scenario)
                    short = '' if prefix == 'ua2mdc' else ' (rc)'
                    bars.append((f'{scenario}{short}\n{shield}', s['crash_rate'],
                                 *s['crash_interval']))
    lines += shield_per_seed(runs)
    lines += spread_foresight(runs)
    fig, (dial, shield_axes) = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, marker in (('risk-conditioned', 'o'), ('fixed alpha', 's')):
        if points[label]:
            x, rate = map(np.array, zip(*points[label]))
            dial.plot(x, rate, marker=marker, label=label)
    dial.set_xlabel('CVaR alpha at decision time')
    dial.set_ylabel('extreme-wind crash rate')
    dial.set_xscale('log')
    dial.grid(alpha=0.3)
    dial.legend(fontsize=8)
    if bars:
        names, rate, low, high = zip(*bars)
        rate, low, high = map(np.array, (rate, low, high))
        shield_axes.bar(range(len(names)), rate, yerr=[rate - low, high - rate], capsize=3)
        shield_axes.set_xticks(range(len(names)), names, fontsize=8)
    shield_axes.set_ylabel('crash rate (95 % Wilson interval)')
    shield_axes.grid(alpha=0.3, axis='y')
    save_figure(fig, path)
    return lines + ['', f'![the risk dial and the shield]({path.name})', '']


def crash_auroc(spread: np.ndarray, crashed: np.ndarray) -> Optional[float]:
    """
    P(a crashed episode's spread > another episode's), ties counted half: the AUROC.

    The Mann-Whitney form; None without both kinds of episode.
    """
    crash, other = spread[crashed], spread[~crashed]
    if not crash.size or not other.size:
        return None
    difference = crash[:, None] - other[None, :]
    return float(((difference > 0) + 0.5 * (difference == 0)).mean())


def spread_foresight(runs: dict) -> list:
    """Tabulate how well an episode's mean epistemic spread singles out crashes (shield off)."""
    lines = ['', "Does the critics' disagreement single out the crashes? An episode's mean "
             'epistemic spread, crashed episodes against the others, shield off (AUROC: 0.5 '
             'is chance, 1 a perfect separation; mean over seeds, with the range):', '',
             '| scenario | seeds | AUROC | mean spread, crashed / other episodes |',
             '|---|---|---|---|']
    for scenario in SHIELD_SCENARIOS:
        aurocs, crashed_spread, other_spread = [], [], []
        for _, evaluation in evaluated(runs, 'ua2mdc', unshielded_file(scenario)):
            episodes = evaluation.get('episodes', {}).get(scenario) or []
            spread = np.array([e['mean_epistemic_std'] for e in episodes])
            crashed = np.array([e['outcome'] == 'crashed' for e in episodes], dtype=bool)
            auroc = crash_auroc(spread, crashed) if episodes else None
            if auroc is not None:
                aurocs.append(auroc)
                crashed_spread.append(spread[crashed].mean())
                other_spread.append(spread[~crashed].mean())
        if aurocs:
            lines.append(f'| {scenario} | {len(aurocs)} | {np.mean(aurocs):.2f} '
                         f'({min(aurocs):.2f}-{max(aurocs):.2f}) | '
                         f'{np.mean(crashed_spread):.2f} / {np.mean(other_spread):.2f} |')
    return lines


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


TESTS = (('best', 'evaluation_test.json'), ('final', 'evaluation_test_final.json'))


def load_validated(folder: Path) -> Optional[dict]:
    """Return a validated run's logs (episodes, validations, evaluations), or None if unstarted."""
    run = load_run(folder)
    if run is None:
        return None
    path = folder / 'validation.csv'
    run['validations'] = list(csv.DictReader(path.open())) if path.exists() else []
    run['trained'] = (folder / 'final.pt').exists() or (folder / 'final.zip').exists()
    return run


def validated_status(label: str, seed: int, run: Optional[dict]) -> str:
    """Return a run's row: episodes trained, why it stopped, crashes, its best validation."""
    if run is None:
        return f'| {label} | {seed} | not started | | | | |'
    rows, validations = run['rows'], run['validations']
    last_two_safe = len(validations) >= 2 and all(v['safe'] == '1' for v in validations[-2:])
    stop = ('safe twice in a row' if last_two_safe else 'budget') if run['trained'] else \
        'training'
    best = [v for v in validations if v['best'] == '1']
    best_cell = '-'
    if best:
        b = best[-1]
        crashed = int(b['variable_crashes']) + int(b['extreme_crashes'])
        flown = 2 * int(b['episodes_per_scenario'])
        noun = 'crash' if crashed == 1 else 'crashes'
        best_cell = f"episode {b['episode']}: {crashed} {noun} of {flown}"
    crashes = sum(r['outcome'] == 'crashed' for r in rows)
    selection = run['evaluations'].get('evaluation_selection.json')
    selection_cell = '-' if selection is None else ' / '.join(
        f"{selection[s]['crashes']} crashes, {selection[s]['successes']} successes"
        for s in ('variable', 'extreme'))
    return (f'| {label} | {seed} | {len(rows)} | {stop} | {crashes} | {best_cell} | '
            f'{selection_cell} |')


def validated_tests(label: str, found: dict, kind: str) -> str:
    """Return a method's test row for best.pt or final.pt: pooled rates and the seed range."""
    evaluations = [(seed, found[seed]) for seed in sorted(found)]
    cells = []
    for scenario in ('variable', 'extreme'):
        pooled = summary(evaluations, scenario)
        for count, rate in (('crashes', 'crash'), ('successes', 'success')):
            rates = [e[scenario][count] / e[scenario]['episodes'] for _, e in evaluations]
            cells.append(f"{percent(pooled[f'{rate}_rate'], pooled[f'{rate}_interval'])} "
                         f'({100 * min(rates):.1f}-{100 * max(rates):.1f})')
    return f'| {label} | {kind} | {len(evaluations)} | ' + ' | '.join(cells) + ' |'


def plot_validations(validated: dict, path: Path) -> None:
    """Plot validation crashes (both scenarios) over training: a line per seed, a panel each."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    methods = list(VALIDATED_METHODS.values())
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.2), sharey=True,
                             squeeze=False)
    for ax, method in zip(axes[0], methods):
        for seed in method.seeds:
            run = validated.get(method.run_name(seed))
            if run and run['validations']:
                v = run['validations']
                ax.plot([int(r['episode']) for r in v],
                        [int(r['variable_crashes']) + int(r['extreme_crashes']) for r in v],
                        marker='.', label=f'seed {seed}')
        ax.set_title(method.label, fontsize=9)
        ax.set_xlabel('training episode')
        if ax.lines:
            ax.legend(fontsize=7)
    axes[0][0].set_ylabel('validation crashes (of 50)')
    save_figure(fig, path)


def load_all_validated(runs_dir: Path) -> dict:
    """Return {run name: its logs, or None if unstarted} for every validated run."""
    return {method.run_name(seed): load_validated(runs_dir / method.run_name(seed))
            for method in VALIDATED_METHODS.values() for seed in method.seeds}


def validated_section(runs_dir: Path, plot_path: Path) -> list:
    """Return the validated runs' section: each run, then best.pt and final.pt on the tests."""
    validated = load_all_validated(runs_dir)
    if not any(validated.values()):
        return []
    lines = ['### Validated runs, run by run', '',
             'Each run: `train --validate-every 50 --validation-episodes 50 --until-safe '
             "--episodes 1000` (the peer: SB3's EvalCallback on the same validation episodes). "
             'Crashes: training episodes that crashed, up to the stop. Best: the validation '
             'kept as best.pt (the peer: best.zip, by mean return). Selection: best.pt on '
             '200 + 200 selection episodes (variable / extreme).', '',
             '| method | seed | episodes | stopped | crashes | best validation | selection |',
             '|---|---|---|---|---|---|---|']
    for method in VALIDATED_METHODS.values():
        lines += [validated_status(method.label, seed, validated[method.run_name(seed)])
                  for seed in method.seeds]
    lines += ['']
    lines += validation_against_selection(validated)
    plot_validations(validated, plot_path)
    lines += [f'![validation crashes over training]({plot_path.name})', '']
    tested = []
    for method in VALIDATED_METHODS.values():
        for kind, file in TESTS:
            found = flown(validated, method, file)
            if found:
                tested.append(validated_tests(method.label, found, kind))
    selection_path = runs_dir.parent / 'selection.json'
    if tested:
        lines += ['On the test episodes (500 + 500, seeds 9000 / 9001), flown once after every '
                  'choice: pooled rates with 95 % Wilson intervals, (the range over seeds).', '',
                  '| method | checkpoint | seeds | variable: crashes | successes | extreme: '
                  'crashes | successes |', '|---|---|---|---|---|---|---|', *tested, '']
        lines += recipe_comparison(validated)
        lines += chosen_tests(validated, selection_path)
        lines += seed_tests(validated)
        lines += paired_tests(validated, selection_path)
    else:
        lines += ['No test episode has been flown yet (they are flown once every choice is '
                  'made).', '']
    return lines


def validation_crash_rate(row: dict) -> float:
    """Return one validation's crashes over both scenarios, as a share of its episodes."""
    crashes = int(row['variable_crashes']) + int(row['extreme_crashes'])
    return crashes / (2 * int(row['episodes_per_scenario']))


def validation_against_selection(validated: dict, last: int = 6) -> list:
    """Each scored run's best validation, last validations, selection and test scores."""
    def crashes(evaluation) -> tuple:   # both scenarios together, as the choice counts them
        both = selection_score(evaluation)
        return both['crashes'], both['episodes']

    rows, pairs = [], []   # pairs: (selection, test) crash rates of the runs flown on both
    for method in VALIDATED_METHODS.values():
        for seed in method.seeds:
            run = validated[method.run_name(seed)]
            selection = run and run['evaluations'].get('evaluation_selection.json')
            best = [v for v in run['validations'] if v['best'] == '1'] if selection else []
            if not best:
                continue
            recent = [validation_crash_rate(v) for v in run['validations'][-last:]]
            test = run['evaluations'].get('evaluation_test.json')
            counts = [None if e is None else crashes(e) for e in (selection, test)]
            cells = ['not flown' if c is None else percent(c[0] / c[1], wilson_interval(*c))
                     for c in counts]
            if test is not None:
                pairs.append([crashed / episodes for crashed, episodes in counts])
            rows.append(f"| {method.label} | {seed} | {best[-1]['episode']} | "
                        f'{100 * validation_crash_rate(best[-1]):.1f} % | '
                        f"{100 * float(np.mean(recent)):.1f} % | {' | '.join(cells)} |")
    if not rows:
        return []
    lines = ['How well a validation of 25 + 25 predicts the kept checkpoint: its crash rate at '
             f"the validation kept as best, the mean of the run's last {last} validations, and "
             'the best checkpoint on the 200 + 200 selection episodes and on the 500 + 500 test '
             'episodes (both scenarios together).', '',
             '| method | seed | best validation | its crashes | last validations, mean | '
             'selection crashes | test crashes |', '|---|---|---|---|---|---|---|', *rows, '']
    rho = spearman(*zip(*pairs)) if len(pairs) > 2 else None
    if rho is not None:
        lines += [f"Spearman's rank correlation of the selection and test crash rates over the "
                  f'{len(pairs)} runs flown on both: {rho:.2f}.', '']
    return lines


def flown(validated: dict, method, file: str) -> dict:
    """Return {seed: evaluation} of a method's runs that have the evaluation `file`."""
    return {seed: run['evaluations'][file] for seed in method.seeds
            if (run := validated[method.run_name(seed)]) and file in run['evaluations']}


def chosen_seeds(selection_path: Path) -> dict:
    """Return {method key: the seed select_policy chose}, for each method it chose for."""
    selection = json.loads(selection_path.read_text()) if selection_path.exists() else {}
    return {key: entry['chosen']['seed'] for key, entry in selection.items()
            if key in VALIDATED_METHODS and (entry or {}).get('chosen')}


def recipe_comparison(validated: dict) -> list:
    """Compare UA2-MDC's pooled best.pt extreme-wind test crashes with each peer's."""
    ours, *peers = VALIDATED_METHODS.values()
    found = flown(validated, ours, 'evaluation_test.json')
    if not found:
        return []
    mine = summary(list(found.items()), 'extreme')
    parts = []
    for peer in peers:
        theirs = flown(validated, peer, 'evaluation_test.json')
        if not theirs:
            continue
        other = summary(list(theirs.items()), 'extreme')
        if mine['crash_interval'][1] < other['crash_interval'][0]:
            verdict = 'below, intervals apart'
        elif mine['crash_interval'][0] > other['crash_interval'][1]:
            verdict = 'above, intervals apart'
        else:
            verdict = 'intervals overlap'
        parts.append(f"{peer.label} {percent(other['crash_rate'], other['crash_interval'])} "
                     f"over {other['seeds']} seeds ({verdict})")
    if not parts:
        return []
    return [f'Extreme-wind test crashes of best.pt, pooled: {ours.label} '
            f"{percent(mine['crash_rate'], mine['crash_interval'])} over {mine['seeds']} seeds; "
            + '; '.join(parts) + '.', '']


def goal_cells(evaluation: dict) -> str:
    """Return one test evaluation's rates per scenario and the goal's verdict, as table cells."""
    cells, verdicts = [], []
    for scenario in ('variable', 'extreme'):
        s = summary([(0, evaluation)], scenario)
        cells += [percent(s['crash_rate'], s['crash_interval']),
                  percent(s['success_rate'], s['success_interval'])]
        verdict = goal_verdict(s['crash_rate'], s['success_rate'], *TEST_GOAL[scenario])
        verdicts.append(f'{scenario} {verdict}')
    return ' | '.join(cells) + f" | {'; '.join(verdicts)}"


TEST_COLUMNS = ('variable: crashes | successes | extreme: crashes | successes | goal |',
                '---|---|---|---|---|')


def chosen_tests(validated: dict, selection_path: Path) -> list:
    """Each method's chosen policy (select_policy) on the test episodes, against the goal."""
    rows = []
    for key, seed in chosen_seeds(selection_path).items():
        method = VALIDATED_METHODS[key]
        evaluation = flown(validated, method, 'evaluation_test.json').get(seed)
        if evaluation:
            rows.append(f'| {method.label} | seed {seed} | {goal_cells(evaluation)} |')
    if not rows:
        return []
    goal = '; '.join(f'{scenario} crashes <= {100 * c:g} %, successes >= {100 * s:g} %'
                     for scenario, (c, s) in TEST_GOAL.items())
    return ["Each method's chosen policy (`scripts/select_policy.py`: of its seeds that land, "
            'the one with the fewest crashes on the selection episodes) on the same test '
            f"episodes; UA2-MDC's is the shipped one. The goal: {goal}.", '',
            f'| method | chosen | {TEST_COLUMNS[0]}', f'|---|---|{TEST_COLUMNS[1]}', *rows, '']


def seed_tests(validated: dict) -> list:
    """Every run's best.pt and final.pt on the test episodes, seed by seed, against the goal."""
    rows = []
    for method in VALIDATED_METHODS.values():
        tests = [(kind, flown(validated, method, file)) for kind, file in TESTS]
        rows += [f'| {method.label} | {seed} | {kind} | {goal_cells(found[seed])} |'
                 for seed in method.seeds for kind, found in tests if seed in found]
    if not rows:
        return []
    return ['Seed by seed, best.pt against final.pt on the test episodes (95 % Wilson '
            'intervals of 500 episodes each) and the goal above:', '',
            f'| method | seed | checkpoint | {TEST_COLUMNS[0]}', f'|---|---|---|{TEST_COLUMNS[1]}',
            *rows, '']


def paired_cells(pairs: list) -> str:
    """Cells for [(before, after) evaluations] flown on the same test episodes, per scenario."""
    cells = []
    for scenario in ('variable', 'extreme'):
        before = sum(b[scenario]['crashes'] for b, _ in pairs)
        after = sum(a[scenario]['crashes'] for _, a in pairs)
        changes = [crash_changes(b['episodes'][scenario], a['episodes'][scenario])
                   for b, a in pairs]
        avoided, added = sum(c[0] for c in changes), sum(c[1] for c in changes)
        cells += [f'{before} -> {after}', changes_cell(avoided, added)]
    return ' | '.join(cells)


def paired_tests(validated: dict, selection_path: Path) -> list:
    """Pair best.pt with final.pt, and UA2-MDC's choice with each peer's, episode by episode."""
    def with_rows(method, file) -> dict:   # only evaluations that kept their episodes pair
        return {seed: e for seed, e in flown(validated, method, file).items() if 'episodes' in e}
    rows = []
    for method in VALIDATED_METHODS.values():
        finals = with_rows(method, 'evaluation_test_final.json')
        bests = with_rows(method, 'evaluation_test.json')
        pairs = [(finals[seed], bests[seed]) for seed in method.seeds
                 if seed in finals and seed in bests]
        if pairs:
            rows.append(f'| {method.label}: final.pt -> best.pt | {len(pairs)} | '
                        f'{paired_cells(pairs)} |')
    chosen = {key: with_rows(VALIDATED_METHODS[key], 'evaluation_test.json').get(seed)
              for key, seed in chosen_seeds(selection_path).items()}
    ours, *peers = VALIDATED_METHODS
    for peer in peers:
        if chosen.get(ours) and chosen.get(peer):
            rows.append(f'| chosen: {VALIDATED_METHODS[peer].label} -> '
                        f'{VALIDATED_METHODS[ours].label} | 1 | '
                        f'{paired_cells([(chosen[peer], chosen[ours])])} |')
    if not rows:
        return []
    return ['Paired on the same test episodes (each is seeded on its own, so episode i starts '
            'alike for every policy): crashes before -> after, and the episodes only the first '
            'crashed / only the second crashed, with the exact two-sided sign test on them.', '',
            '| comparison | seeds | variable: crashes | crashed by the first only / the second '
            'only | extreme: crashes | crashed by the first only / the second only |',
            '|---|---|---|---|---|---|', *rows, '']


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


def scenario_rates(evaluation: dict) -> str:
    """Return one evaluation's crash and success rates per scenario, with Wilson intervals."""
    parts = []
    for scenario, name in (('variable', 'variable wind'), ('extreme', 'extreme wind')):
        s = summary([(0, evaluation)], scenario)
        parts.append(f"{name}: crashes {percent(s['crash_rate'], s['crash_interval'])}, "
                     f"successes {percent(s['success_rate'], s['success_interval'])}")
    return '; '.join(parts)


def crowd_shipped_text(results: Path) -> list:
    """Return what the shipped crowd is and how it flies its test episodes (the README's)."""
    folder = results / 'crowd'
    if not (folder / 'choice.json').exists():
        return []
    job = json.loads((folder / 'choice.json').read_text())['chosen_job']
    members = ', '.join(Path(p).parent.name for p in job['members'])
    judges = ', '.join(Path(p).parent.name for p in job['judges'])
    rule = job['rule']
    how = {'mean': 'flying their mean action',
           'judged': 'flying the member its judges score highest',
           'gated': f"flying their mean until they disagree by more than {rule['gate']:.3f}"}
    text = [f"The shipped decision is a crowd (`models/ua2mdc_crowd.pt`) of {len(job['members'])} "
            f"validated policies ({members}), {how[rule['name']]}"
            + (f" (the critics of {judges}, CVaR at alpha {rule['alpha']:g})" if judges else '')
            + ', chosen on selection episodes alone (`scripts/crowd_search.py`).']
    tests = {n: folder / 'test' / f'{n}.json' for n in ('chosen', 'single')}
    if tests['chosen'].exists():
        flown = {n: json.loads(p.read_text()) for n, p in tests.items() if p.exists()}
        parts = []
        for scenario in CROWD_SCENARIOS:
            s = summary([(0, flown['chosen'])], scenario)
            parts.append(f"{scenario}: crashes {percent(s['crash_rate'], s['crash_interval'])}, "
                         f"successes {percent(s['success_rate'], s['success_interval'])}")
        text.append('On its test episodes (500 per scenario, flown once after every choice, '
                    '`results/crowd/test/chosen.json`; heavy: gravity -11.5, met by no '
                    f"training episode) it gives {'; '.join(parts)} (95 % Wilson intervals).")
        if 'single' in flown:
            changes = [crash_changes(flown['single']['episodes'][s],
                                     flown['chosen']['episodes'][s]) for s in CROWD_SCENARIOS]
            avoided, added = sum(c[0] for c in changes), sum(c[1] for c in changes)
            crashes = {n: sum(e[s]['crashes'] for s in CROWD_SCENARIOS) for n, e in flown.items()}
            text.append(f"On the same episodes the single policy crashed {crashes['single']} "
                        f"times to the crowd's {crashes['chosen']}: {avoided} episodes crashed "
                        f'by the single policy alone, {added} by the crowd alone (sign test p '
                        f'= {sign_test(avoided, added):.2g}).')
    return text


def shipped_line(results: Path) -> str:
    """Return what the shipped decision is and how it flies, for the README beside the demo."""
    training = results / 'shipped_training'
    text = crowd_shipped_text(results)
    single = 'The single policy (`checkpoint:=ua2mdc_lander`)' if text else \
        'The shipped policy'
    source = training / 'source.json'
    if source.exists():
        run = json.loads(source.read_text())['run']
        text.append(f'{single} is `{run}` (best.pt), chosen among the validated '
                    'UA2-MDC seeds on selection episodes alone (`scripts/select_policy.py`).')
        test = training / 'evaluation_test.json'
        if test.exists():
            evaluation = json.loads(test.read_text())
            flown = f"{evaluation['variable']['episodes']} + {evaluation['extreme']['episodes']}"
            text.append(f'On test episodes that no choice had seen ({flown}, flown once after '
                        'every choice, `results/shipped_training/evaluation_test.json`) it '
                        f'gives {scenario_rates(evaluation)}.')
    path = training / 'evaluation.json'
    if not path.exists():
        text.append('Its evaluation on the fixed 500 + 500 episodes is not yet committed.')
    else:
        evaluation = json.loads(path.read_text())
        text.append(f"On the fixed evaluation episodes ({evaluation['variable']['episodes']} + "
                    f"{evaluation['extreme']['episodes']}, `results/shipped_training/"
                    f'evaluation.json`) it gives {scenario_rates(evaluation)} (95 % Wilson '
                    'intervals).')
    return ' '.join(text)


def alarm_reports(results: Path) -> list:
    """Return (policy folder name, report) of each fitted crash alarm (scripts/fit_alarm.py)."""
    return [(path.parent.name, json.loads(path.read_text()))
            for path in sorted((results / 'alarm').glob('*/report.json'))]


def alarm_row(report: dict, scenario: str, rate: str = '0.01') -> dict:
    return report['scenarios'][scenario]['alarm'][rate]


def alarm_section(results: Path) -> list:
    """Return the crash alarm's headline table, one row per policy and scenario, at 1 %."""
    reports = alarm_reports(results)
    if not reports:
        return []
    lines = ['### Crash alarm: warnings before a crash, on flights the fit never saw', '',
             "Each policy's alarm (`policies/alarm.py`) was fitted by `scripts/fit_alarm.py` on "
             'its own calibration flights (seeds 6500 / 6501, and 6502 for the heavy lander '
             "where a policy's flights include it) and is reported on the evaluation flights "
             '(5000 / 5001 / 5002), at the threshold that puts 1 % of crash-free calibration '
             'flight time under alarm. Warned: crashes with an alarm before the crash; >= 1 s: '
             'the first alarm came at least 1 s before it (95 % Wilson interval); warning times '
             'count an unwarned crash as 0 s. The baselines are the raw epistemic spread and, '
             "for a crowd, its members' spread, each with its own threshold at the same "
             'false-alarm rate. Full reports, with 5 % and 10 % '
             'and the reliability diagrams: `alarm/<policy>/report.md`.', '',
             '| policy | scenario | crashes | alarm | warned | >= 1 s ahead | median warning '
             '(s) | non-crash time under alarm | Brier (constant) |',
             '|---|---|---|---|---|---|---|---|---|']
    for name, report in reports:
        for scenario, rows in report['scenarios'].items():
            pair = alarm_row(report, scenario)
            reliability = rows['reliability']
            for kind, label in (('model', 'fitted'), ('raw_spread', 'raw spread'),
                                ('raw_member_spread', 'raw member spread')):
                row = pair.get(kind)
                if not row or not row['crashes']:
                    continue
                low, high = row['recall_1s_interval']
                brier = (f"{reliability['brier']:.4f} ({reliability['brier_constant']:.4f})"
                         if kind == 'model' else '')
                lines.append(f"| {name} | {scenario} | {row['crashes']} | {label} | "
                             f"{row['recall']:.0%} | {row['recall_1s']:.0%} [{max(low, 0):.0%}, "
                             f"{high:.0%}] | {row['median_warning_s']:.2f} | "
                             f"{row['false_alarm_time']:.1%} | {brier} |")
    return lines + ['']


SHIPPED_ALARMS = ('ua2mdc_crowd', 'ua2mdc_lander')   # the shipped decision's first


def alarm_line(results: Path) -> str:
    """Return what the shipped decision's crash alarm does on unseen flights, for the guide."""
    reports = dict(alarm_reports(results))
    name = next((n for n in SHIPPED_ALARMS if n in reports), None)
    report = reports.get(name)
    if report is None or 'extreme' not in report['scenarios'] or not report['calibration']:
        return "The shipped decision's crash alarm is not yet fitted."
    model = alarm_row(report, 'extreme')['model']
    baseline = alarm_row(report, 'extreme')['raw_spread']
    members = alarm_row(report, 'extreme').get('raw_member_spread')
    wide = alarm_row(report, 'extreme', '0.1')['model']
    low, high = model['recall_1s_interval']
    return (f"Measured on {report['scenarios']['extreme']['flights']} extreme-wind flights that "
            f'the fit never saw (`results/alarm/{name}/report.md`), at 1 % false-alarm time '
            f"the shipped {'crowd' if 'crowd' in name else 'policy'}'s alarm came before "
            f"{model['recall']:.0%} of its "
            f"{model['crashes']} crashes, at least 1 s ahead for {model['recall_1s']:.0%} "
            f"[{low:.0%}, {high:.0%}] (median warning {model['median_warning_s']:.2f} s); the "
            f"raw epistemic spread with a threshold set the same way: {baseline['recall']:.0%} "
            f"and {baseline['recall_1s']:.0%} (median {baseline['median_warning_s']:.2f} s)"
            + (f"; its members' spread: {members['recall']:.0%} and {members['recall_1s']:.0%} "
               f"(median {members['median_warning_s']:.2f} s)" if members else '') + '. On '
            f"those flights {model['false_alarm_time']:.1%} of crash-free flight time was under "
            f"alarm; at 10 % false-alarm time, {wide['recall_1s']:.0%} of the crashes were "
            f"warned at least 1 s ahead (median {wide['median_warning_s']:.2f} s)."
            + (' At 1 % false-alarm time most of these crashes were warned less than 1 s ahead: '
               'treat the alarm as a last-moment warning, not a forecast.'
               if model['recall_1s'] < 0.5 else '')
            + (f" {model['crashes']} crashes are too few to say how early it warns in general."
               if model['crashes'] < 20 else ''))


def pooled_rates(label: str, found: list) -> str:
    """Return a method's pooled crash and success rates per scenario, as one clause."""
    v, e = summary(found, 'variable'), summary(found, 'extreme')
    return (f"{label}, {len(found)} seed{'s' if len(found) > 1 else ''}: crashes "
            f"{percent(v['crash_rate'], v['crash_interval'])} (variable) / "
            f"{percent(e['crash_rate'], e['crash_interval'])} (extreme), successes "
            f"{percent(v['success_rate'], v['success_interval'])} / "
            f"{percent(e['success_rate'], e['success_interval'])}")


def seeds_line(runs: dict, runs_dir: Path) -> str:
    """Return what the seeds say, for the README's results paragraph: the test rows first."""
    validated = load_all_validated(runs_dir)
    tested = [pooled_rates(method.label, found) for method in VALIDATED_METHODS.values()
              if (found := list(flown(validated, method, 'evaluation_test.json').items()))]
    first = [pooled_rates(label, found) for _, label, prefix, file in ROWS
             if (found := evaluated(runs, prefix, file))]
    lines = []
    if tested:
        lines.append('Validated while training, best checkpoint kept, on test episodes no choice '
                     'had seen (500 + 500 per seed, pooled, 95 % Wilson intervals): '
                     + '; '.join(tested) + '.')
    if first:
        lines.append('The first round (final checkpoint after 1000 episodes, evaluation episodes '
                     '5000 / 5001): ' + '; '.join(first)
                     + '. The paper: 0 crashes for UA2-MDC in both.')
    return '\n\n'.join(lines) or 'No run is evaluated yet.'


def replace_between_markers(path: Path, name: str, text: str) -> None:
    """Put `text` between <!-- name --> and <!-- /name --> in the file at `path`."""
    content = path.read_text()
    start, end = f'<!-- {name} -->', f'<!-- /{name} -->'
    if start not in content or end not in content:
        raise SystemExit(f'make_results: {path} lacks the markers {start} ... {end}')
    head, rest = content.split(start, 1)
    path.write_text(head + start + '\n' + text + '\n' + end + rest.split(end, 1)[1])


# -- the crowd (scripts/crowd_search.py) -------------------------------------------------------
CROWD_SCENARIOS = ('variable', 'extreme', 'heavy')
# issue 48's goal on the crowd's test episodes: (most crashes, least successes) per scenario
CROWD_GOAL = {'variable': (0.0, 0.98), 'extreme': (0.002, 0.97), 'heavy': (0.01, 0.90)}
# the test flights (results/crowd/test/<name>.json) and what each row is
CROWD_TEST_ROWS = (('chosen', 'the chosen crowd (shipped)'),
                   ('mean', "its members' mean"),
                   ('judged_cvar', 'its members judged by UA2-MDC critics (CVaR, eq. 9)'),
                   ('judged_min_q', 'its members judged by TD3 critics (min Q)'),
                   ('single', 'the single policy (`ua2mdc_lander`)'))


CROWD_CALIBRATION_EPISODES_TEXT = ("the members' spread over the crash-free flights of 100 + "
                                   '100 calibration episodes (6800 / 6801)')


def outcome_cells(evaluation: dict, scenarios=('variable', 'extreme')) -> str:
    """Return crashes / successes / time-outs per scenario, as counts."""
    return ' | '.join(f"{evaluation[s]['crashes']} / {evaluation[s]['successes']} / "
                      f"{evaluation[s]['timed_out']}" for s in scenarios)


def crowd_rule_label(job: dict, choice: dict) -> str:
    """Return what a flight's rule is; choice (choice.json) says which judges are of which kind."""
    rule = job['rule']
    if rule['name'] == 'mean':
        return "members' mean"
    judges = 'UA2-MDC judges (CVaR)' if job['judges'] == choice['judges']['cvar'] \
        else 'TD3 judges (min Q)'
    if rule['name'] == 'judged':
        return f'judged by {judges}'
    return f"gated at spread {rule['gate']:.3f}, margin {rule['margin']:g}, {judges}"


def crowd_selection(folder: Path) -> list:
    choice = json.loads((folder / 'choice.json').read_text())
    member_names = {name: ', '.join(Path(p).parent.name for p in paths)
                    for name, paths in choice['member_sets'].items()}
    lines = ['### Several validated policies flown as one: the crowd', '',
             "A crowd (`policies/crowd.py`) flies the members' actions as one decision under a "
             'rule; `scripts/crowd_search.py` holds the rule that chose it, committed before '
             'its first flight, and the search log (`results/crowd/select.log`). Selection: '
             "the 200 + 200 selection episodes (8500 / 8501) of the single policies' choice; "
             f'the gate candidates come from {CROWD_CALIBRATION_EPISODES_TEXT}; no heavy '
             'episode and no test episode was flown before the choice.', '',
             '| candidate | members | rule | variable: crashes / successes / time-outs | '
             'extreme: crashes / successes / time-outs | chosen |', '|---|---|---|---|---|---|']
    kept = choice['kept_set']
    for path in sorted((folder / 'selection').glob('*.json')):
        if path.stem == 'calibration':
            continue
        evaluation = json.loads(path.read_text())
        job = evaluation['job']
        members = next((name for name, paths in choice['member_sets'].items()
                        if paths == job['members']), kept)
        mark = '**chosen**' if path.stem == choice['chosen'] else \
            ('kept (stage 1)' if path.stem == f'mean_{kept}' else '')
        lines.append(f'| {path.stem} | {members} | {crowd_rule_label(job, choice)} | '
                     f'{outcome_cells(evaluation)} | {mark} |')
    lines += ['', 'Member sets: ' + '; '.join(f'`{n}`: {m}' for n, m in member_names.items())
              + '.', '']
    return lines


def crowd_flight_auroc(evaluation: dict, key: str) -> Optional[float]:
    """
    Return the AUROC of a per-flight mean (key) telling heavy flights from extreme-wind ones.

    None where the flights lack it, or it never varies.
    """
    rows = evaluation['episodes']
    if not all(key in r for s in ('heavy', 'extreme') for r in rows[s]):
        return None
    values = np.array([r[key] for s in ('heavy', 'extreme') for r in rows[s]])
    if np.all(values == values[0]):   # a signal this decision does not have (no judges)
        return None
    heavy = np.array([s == 'heavy' for s in ('heavy', 'extreme') for _ in rows[s]])
    return crash_auroc(values, heavy)


def crowd_tests(folder: Path) -> list:
    tests = {name: json.loads((folder / 'test' / f'{name}.json').read_text())
             for name, _ in CROWD_TEST_ROWS if (folder / 'test' / f'{name}.json').exists()}
    labels = dict(CROWD_TEST_ROWS)
    if 'chosen' in tests:    # what it is; a peer that is the chosen crowd is flown once
        choice = json.loads((folder / 'choice.json').read_text())
        labels['chosen'] += ': ' + crowd_rule_label(tests['chosen']['job'], choice)
    if not tests:
        return ["The crowd's test flights are not yet committed.", '']
    goal = '; '.join(f'{s} crashes <= {100 * c:g} %, successes >= {100 * k:g} %'
                     for s, (c, k) in CROWD_GOAL.items())
    lines = ["On the crowd's test episodes (9200 / 9201 / 9202: variable, extreme and the "
             'heavy lander, gravity -11.5, which no training episode met; 500 each), flown '
             'once after the choice, with 95 % Wilson intervals. The goal: '
             f'{goal}.', '',
             '| decision | variable: crashes | successes | extreme: crashes | successes | '
             'heavy: crashes | successes | goal |', '|---|---|---|---|---|---|---|---|']
    for name, _ in CROWD_TEST_ROWS:
        if name not in tests:
            continue
        label = labels[name]
        cells, verdicts = [], []
        for scenario in CROWD_SCENARIOS:
            s = summary([(0, tests[name])], scenario)
            cells += [percent(s['crash_rate'], s['crash_interval']),
                      percent(s['success_rate'], s['success_interval'])]
            verdicts.append(f'{scenario} ' + goal_verdict(s['crash_rate'], s['success_rate'],
                                                          *CROWD_GOAL[scenario]))
        lines.append(f"| {label} | {' | '.join(cells)} | {'; '.join(verdicts)} |")
    lines.append('')
    if 'single' in tests:
        lines += ['Paired with the single policy on the same episodes: crashes single -> crowd, '
                  'the episodes only the single policy crashed / only the crowd crashed, and '
                  'the exact two-sided sign test on them (pooled: the three scenarios '
                  'together).', '',
                  '| decision | variable | extreme | heavy | pooled |', '|---|---|---|---|---|']
        for name, _ in CROWD_TEST_ROWS[:-1]:
            if name not in tests:
                continue
            label = labels[name]
            cells, pooled = [], [0, 0]
            for scenario in CROWD_SCENARIOS:
                before = tests['single']['episodes'][scenario]
                after = tests[name]['episodes'][scenario]
                avoided, added = crash_changes(before, after)
                pooled = [pooled[0] + avoided, pooled[1] + added]
                cells.append(f"{tests['single'][scenario]['crashes']} -> "
                             f"{tests[name][scenario]['crashes']}: "
                             f'{changes_cell(avoided, added)}')
            cells.append(changes_cell(*pooled))
            lines.append(f"| {label} | {' | '.join(cells)} |")
        lines.append('')
    rows = []
    for name, _ in CROWD_TEST_ROWS:
        if name not in tests or 'single' in tests[name]['job']:   # a single policy: no members
            continue
        label = labels[name]
        member = crowd_flight_auroc(tests[name], 'mean_member_spread')
        critic = crowd_flight_auroc(tests[name], 'mean_epistemic_std')
        judged = {s: np.mean([r['member_fraction'] for r in tests[name]['episodes'][s]])
                  for s in CROWD_SCENARIOS}
        rows.append(f'| {label} | ' + ' | '.join(
            '-' if v is None else f'{v:.2f}' for v in (member, critic)) + ' | ' +
            ' / '.join(f'{100 * judged[s]:.1f} %' for s in CROWD_SCENARIOS) + ' |')
    single = tests.get('single')
    critic = crowd_flight_auroc(single, 'mean_epistemic_std') if single else None
    if critic is not None:
        rows.append(f"| {dict(CROWD_TEST_ROWS)['single']} | - | {critic:.2f} | - |")
    lines += ['Does the crowd know an unfamiliar world? Per test flight, its mean member spread '
              "and its critics' mean epistemic spread: the AUROC of each telling heavy flights "
              'from extreme-wind ones (0.5: no better than chance; below 0.5: lower in heavy '
              'flights), and the share of decisions a member (not the mean) flew, per '
              'scenario.', '', '| decision | member spread AUROC | critic spread AUROC | '
              'decisions by a member: variable / extreme / heavy |', '|---|---|---|---|',
              *rows, '']
    continuity = [(n, json.loads(p.read_text())) for n, p in
                  ((n, folder / 'test' / f'continuity_{n}.json') for n in ('chosen', 'single'))
                  if p.exists()]
    if continuity:
        lines += ['The continuity row (test episodes 9000 / 9001, 500 each, which every '
                  'earlier test table reads):', '',
                  f'| decision | {TEST_COLUMNS[0]}', f'|---|{TEST_COLUMNS[1]}']
        lines += [f'| {labels[n]} | {goal_cells(e)} |' for n, e in continuity]
        lines.append('')
    return lines


def crowd_section(results: Path) -> list:
    folder = results / 'crowd'
    if not (folder / 'choice.json').exists():
        return []
    return crowd_selection(folder) + crowd_tests(folder)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--results', type=Path, default=RESULTS,
                        help='the results folder (runs/ inside it)')
    args = parser.parse_args(argv)
    results = args.results
    runs = load_runs(results / 'runs')
    if not runs:
        print(f'make_results: no runs under {results / "runs"}', file=sys.stderr)
        return 1
    plot_learning_curves(runs, results / 'learning_curves.png')
    lines = ['# Results: UA2-MDC, TD3 and DDPG on the windy Lunar Lander, over seeds', '',
             'Generated by `python scripts/make_results.py` from the logs in `runs/`; the '
             'discussion below the tables is `results/notes.md`. Definitions: a crash is '
             'the -100 terminal (hull on the ground or out of bounds); a success is a landing '
             '(the lander came to rest) with return >= 200; a timed-out episode is never a '
             'success.', '', '## The tables', '']
    lines += training_table(runs)
    lines += ['![crash and success rates over training](learning_curves.png)', '']
    lines += seed_traces(runs, results / 'seed_traces.png')
    lines += ["Evaluation: each finished run's final checkpoint, no learning, 500 variable-wind "
              'episodes (evaluation seed 5000) and 500 extreme-wind episodes (seed 5001), each '
              'episode seeded on its own (env, wind schedule, torch), disjoint from the '
              'training seeds 0-4. Crash and success rates pool all episodes of all seeds '
              '(95 % Wilson interval); rewards and steps are means over seeds +- the std over '
              "seeds. The paper's numbers are its Tables III and IV (100 episodes).", '']
    lines += evaluation_tables(runs)
    if (results / 'landing.gif').exists():
        lines += ["The shipped policy's first extreme-wind evaluation episode, with the chosen "
                  "action's mean CVaR and its epistemic spread (`scripts/make_landing_gif.py`):",
                  '', '![one extreme-wind landing](landing.gif)', '']
    lines += alpha_sweep(runs, results / 'alpha_sweep.png')
    lines += safety_sections(runs, results / 'safety.png')
    ros_rows = load_ros_training(results / 'ros_training' / 'train_ros.log')
    if ros_rows:
        reference = runs.get('ua2mdc_seed0', {}).get('rows')
        lines += ros_training_section(ros_rows, reference, results / 'ros_training.png')
    lines += alarm_section(results)
    lines += validated_section(results / 'runs', results / 'validation.png')
    lines += crowd_section(results)
    notes = results / 'notes.md'
    if notes.exists():
        lines += [notes.read_text()]
    (results / 'README.md').write_text('\n'.join(lines) + '\n')
    if results == RESULTS:  # the package's README and guide quote these lines
        replace_between_markers(ROOT / 'README.md', 'results:seeds',
                                seeds_line(runs, results / 'runs'))
        replace_between_markers(ROOT / 'README.md', 'results:shipped', shipped_line(results))
        replace_between_markers(ROOT / 'docs' / 'GUIDE.md', 'results:alarm',
                                alarm_line(results))
    print(f"make_results: wrote {results / 'README.md'}, learning_curves.png, seed_traces.png, "
          'alpha_sweep.png, safety.png, validation.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
