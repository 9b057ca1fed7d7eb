# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""What every results table shares: the run logs, the pooled rates, the goals and the cells."""

import csv
import json
import math
from pathlib import Path

import numpy as np

from run_experiments import ALPHA_SWEEP, SEEDS

from .stats import sign_test, wilson_interval

ROOT = Path(__file__).resolve().parents[2]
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
# the shield's goal: (crash rate at most, success rate at least) per scenario
SHIELD_GOAL = {'variable': (0.005, 0.95), 'extreme': (0.01, 0.86)}
# the shipped policy's goal on the test episodes: (crash rate at most, success rate at least)
TEST_GOAL = {'variable': (0.005, 0.95), 'extreme': (0.01, 0.90)}
# the UA2-MDC agents traced per seed and shielded: (label, run prefix)
UA2MDC_AGENTS = (('alpha 0.25', 'ua2mdc'), ('risk-conditioned', 'ua2mdc_risk'))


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


def rate_cells(found: list) -> list:
    """Return the crash and success rates with intervals, variable then extreme wind."""
    cells = []
    for scenario in ('variable', 'extreme'):
        s = summary(found, scenario)
        cells += [percent(s['crash_rate'], s['crash_interval']),
                  percent(s['success_rate'], s['success_interval'])]
    return cells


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


def crash_changes(before: list, after: list) -> tuple:
    """(avoided, added): of the same seeded episodes, crashed before and not after, and back."""
    avoided = sum(b['outcome'] == 'crashed' and a['outcome'] != 'crashed'
                  for b, a in zip(before, after))
    added = sum(b['outcome'] != 'crashed' and a['outcome'] == 'crashed'
                for b, a in zip(before, after))
    return avoided, added


def changes_cell(avoided: int, added: int) -> str:
    return f'{avoided} / {added} (p = {sign_test(avoided, added):.2g})'


def scenario_rates(evaluation: dict) -> str:
    """Return one evaluation's crash and success rates per scenario, with Wilson intervals."""
    parts = []
    for scenario, name in (('variable', 'variable wind'), ('extreme', 'extreme wind')):
        s = summary([(0, evaluation)], scenario)
        parts.append(f"{name}: crashes {percent(s['crash_rate'], s['crash_interval'])}, "
                     f"successes {percent(s['success_rate'], s['success_interval'])}")
    return '; '.join(parts)


def pooled_rates(label: str, found: list) -> str:
    """Return a method's pooled crash and success rates per scenario, as one clause."""
    v, e = summary(found, 'variable'), summary(found, 'extreme')
    return (f"{label}, {len(found)} seed{'s' if len(found) > 1 else ''}: crashes "
            f"{percent(v['crash_rate'], v['crash_interval'])} (variable) / "
            f"{percent(e['crash_rate'], e['crash_interval'])} (extreme), successes "
            f"{percent(v['success_rate'], v['success_interval'])} / "
            f"{percent(e['success_rate'], e['success_interval'])}")


def replace_between_markers(path: Path, name: str, text: str) -> None:
    """Put `text` between <!-- name --> and <!-- /name --> in the file at `path`."""
    content = path.read_text()
    start, end = f'<!-- {name} -->', f'<!-- /{name} -->'
    if start not in content or end not in content:
        raise SystemExit(f'make_results: {path} lacks the markers {start} ... {end}')
    head, rest = content.split(start, 1)
    path.write_text(head + start + '\n' + text + '\n' + end + rest.split(end, 1)[1])


def outcome_cells(evaluation: dict, scenarios=('variable', 'extreme')) -> str:
    """Return crashes / successes / time-outs per scenario, as counts."""
    return ' | '.join(f"{evaluation[s]['crashes']} / {evaluation[s]['successes']} / "
                      f"{evaluation[s]['timed_out']}" for s in scenarios)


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
