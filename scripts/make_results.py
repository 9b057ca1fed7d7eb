"""Regenerate results/README.md's tables and plots from the committed logs:
results/<algorithm>_seed0/{episodes.csv, evaluation.json, config.json} (the in-process runs)
and results/ros_training/train_ros.log (the raw output of training through ROS).

    python scripts/make_results.py

The hand-written discussion in results/notes.md is appended verbatim.
"""

import csv
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / 'results'
RUNS = (('ua2mdc', 'UA2-MDC (alpha = 0.25)'), ('ddpg', 'DDPG'), ('td3', 'TD3'))
# Tables III and IV of the paper (mean of its runs; parameters as it reports them)
PAPER = {
    'variable': {'ua2mdc': (232, 318, 0, 83), 'ddpg': (206, 518, 3, 74), 'td3': (248, 349, 8, 90)},
    'extreme': {'ua2mdc': (214, 307, 0, 78), 'ddpg': (171, 616, 5, 57), 'td3': (190, 437, 8, 73)},
    'parameters': {'ua2mdc': 413_449, 'ddpg': 137_475, 'td3': 206_340},
}


def load_run(algorithm: str):
    folder = RESULTS / f'{algorithm}_seed0'
    if not (folder / 'episodes.csv').exists():
        return None
    rows = list(csv.DictReader((folder / 'episodes.csv').open()))
    evaluation = folder / 'evaluation.json'
    config = json.loads((folder / 'config.json').read_text())
    return {'rows': rows, 'config': config,
            'evaluation': json.loads(evaluation.read_text()) if evaluation.exists() else None}


def running_rates(rows):
    crashed = np.array([r['outcome'] == 'crashed' for r in rows], dtype=float)
    success = np.array([int(r['success']) for r in rows], dtype=float)
    n = np.arange(1, len(rows) + 1)
    return np.cumsum(crashed) / n, np.cumsum(success) / n


def rolling(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Mean over the last `window` episodes (fewer at the start)."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def plot(runs, path: Path) -> None:
    """Top row: running rates over all episodes so far (the paper's Fig. 1); bottom row: the
    same over the last 100 episodes."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for algorithm, label in RUNS:
        run = runs.get(algorithm)
        if run is None:
            continue
        rows = run['rows']
        crashed = np.array([r['outcome'] == 'crashed' for r in rows], dtype=float)
        success = np.array([int(r['success']) for r in rows], dtype=float)
        episodes = np.arange(1, len(rows) + 1)
        collision_rate, success_rate = running_rates(rows)
        axes[0, 0].plot(episodes, collision_rate, label=label)
        axes[0, 1].plot(episodes, success_rate, label=label)
        axes[1, 0].plot(episodes, rolling(crashed), label=label)
        axes[1, 1].plot(episodes, rolling(success), label=label)
    titles = (('Collision rate, running', 'Success rate, running'),
              ('Collision rate, last 100 episodes', 'Success rate, last 100 episodes'))
    for row in range(2):
        for col in range(2):
            ax = axes[row, col]
            ax.set_title(f'{titles[row][col]} (seed 0)')
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            if row == 1:
                ax.set_xlabel('training episode')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# one line of the monitor's log per landing (ua2mdc_ros/monitor_node.py)
LANDING = re.compile(
    r'landing (?P<episode>\d+): (?P<outcome>[A-Z_]+)(?P<success> \(success\))?, return '
    r'(?P<ret>-?[\d.]+), (?P<steps>\d+) steps, wind (?P<wind>-?[\d.]+), turbulence '
    r'(?P<turbulence>-?[\d.]+) \| mean CVaR (?P<cvar>\S+), epistemic (?P<epistemic>\S+), '
    r'aleatoric (?P<aleatoric>\S+)$')


def load_ros_training(path: Path):
    """The landings the monitor logged while training through ROS, in episode order."""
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
    """Success and crash rates per block of 100 episodes through ROS, beside the in-process
    UA2-MDC run over the same episodes, and a plot of both."""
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
    for ax, title in zip(axes, ('Collision rate', 'Success rate')):
        ax.set_title(f'UA2-MDC {title.lower()}, last 100 episodes')
        ax.set_ylim(0, 1)
        ax.set_xlabel('training episode')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    lines = ['### Training through ROS (UA2-MDC, `scripts/train_ros.sh`)', '',
             f'{len(rows)} episodes from scratch through the three nodes as separate processes '
             '(lock-step sim_bridge, seed 0, Table I schedule; policy_node in explore mode; '
             'trainer_node at 1 update per transition shipping weights every 250 updates). '
             'Read from the monitor lines of `ros_training/train_ros.log`; the in-process '
             'columns are the first episodes of `ua2mdc_seed0/episodes.csv`.', '',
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


def fmt(value, digits=0):
    return '-' if value is None else f'{value:.{digits}f}'


def table(runs, scenario: str) -> list:
    title = {'variable': 'Table III: variable landing conditions (100 episodes)',
             'extreme': 'Table IV: extreme landing conditions, wind 20 / turbulence 2 (100 '
                        'episodes)'}[scenario]
    header = '| | ' + ' | '.join(f'{label} ours | paper' for _, label in RUNS) + ' |'
    lines = [f'### {title}', '', header, '|---|' + '---|---|' * len(RUNS)]
    for index, (key, name) in enumerate((('rewards', 'Rewards'), ('steps', 'Steps'),
                                         ('crashes', 'Crashes'), ('successes', 'Success'))):
        cells = []
        for algorithm, _ in RUNS:
            run = runs.get(algorithm)
            ours = None
            if run and run['evaluation']:
                ours = run['evaluation'][scenario][key]
            cells += [fmt(ours), str(PAPER[scenario][algorithm][index])]
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    if scenario == 'variable':
        cells = []
        for algorithm, _ in RUNS:
            run = runs.get(algorithm)
            cells += [f"{run['config']['parameter_count']:,}" if run else '-',
                      f"{PAPER['parameters'][algorithm]:,}"]
        lines.append('| Parameters | ' + ' | '.join(cells) + ' |')
    return lines + ['']


def training_table(runs) -> list:
    lines = ['### Training runs (1000 episodes, Table I schedule, seed 0)', '',
             '| | episodes | env steps | wall time | steps/s | crashes | successes | '
             'last 100: crash / success |', '|---|---|---|---|---|---|---|---|']
    for algorithm, label in RUNS:
        run = runs.get(algorithm)
        if run is None:
            lines.append(f'| {label} | not run | | | | | | |')
            continue
        rows = run['rows']
        steps = int(rows[-1]['total_steps'])
        wall = float(rows[-1]['wall_time_s'])
        last = rows[-100:]
        planned = int(run['config'].get('episodes', len(rows)))
        done = f'{len(rows)}' if len(rows) >= planned else f'{len(rows)} (in progress)'
        lines.append(
            f"| {label} | {done} | {steps:,} | {wall / 60:.0f} min | {steps / wall:.0f} | "
            f"{sum(r['outcome'] == 'crashed' for r in rows)} | "
            f"{sum(int(r['success']) for r in rows)} | "
            f"{sum(r['outcome'] == 'crashed' for r in last)} / "
            f"{sum(int(r['success']) for r in last)} |")
    return lines + ['']


def main() -> int:
    runs = {algorithm: load_run(algorithm) for algorithm, _ in RUNS}
    runs = {k: v for k, v in runs.items() if v is not None}
    if not runs:
        print('make_results: no runs under results/', file=sys.stderr)
        return 1
    plot(runs, RESULTS / 'learning_curves.png')
    lines = ['# Results: UA2-MDC, DDPG and TD3 on the windy Lunar Lander, seed 0', '',
             'Generated by `python scripts/make_results.py` from the logs in this folder; '
             'the discussion below the tables is `results/notes.md`.', '']
    lines += training_table(runs)
    lines += ['![running collision and success rates](learning_curves.png)', '']
    lines += ['Evaluation: the final checkpoint in deployment mode (no learning), evaluation '
              'seeds 1000 (variable) and 1001 (extreme), disjoint from the training seed 0. '
              'Rewards and steps are means over the episodes; crashes and successes counts. '
              "The paper's numbers are its Tables III and IV.", '']
    lines += table(runs, 'variable') + table(runs, 'extreme')
    ros_rows = load_ros_training(RESULTS / 'ros_training' / 'train_ros.log')
    if ros_rows:
        lines += ros_training_section(ros_rows, runs.get('ua2mdc', {}).get('rows'),
                                      RESULTS / 'ros_training.png')
    notes = RESULTS / 'notes.md'
    if notes.exists():
        lines += [notes.read_text()]
    (RESULTS / 'README.md').write_text('\n'.join(lines) + '\n')
    print(f"make_results: wrote {RESULTS / 'README.md'} and learning_curves.png")
    return 0


if __name__ == '__main__':
    sys.exit(main())
