# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Draw one training run's learning curves to a PNG, for people who do not run TensorBoard.

    python scripts/plot_run.py results/runs/ua2mdc_seed0            # -> <run>/curves.png
    python scripts/plot_run.py RUN_DIR --output curves.png

Reads RUN_DIR/episodes.csv (written by `train`): episode return with its mean over the last
100 episodes, crash and success rates over the last 100 episodes, and the epistemic spread
(std of CVaR across critics, mean over each episode's decisions).
"""

import argparse
import csv
from pathlib import Path
import sys

import numpy as np

WINDOW = 100


def rolling_mean(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Mean over the last `window` values (fewer at the start); NaNs are skipped."""
    out = np.full(values.shape, np.nan)
    for i in range(len(values)):
        part = values[max(0, i + 1 - window):i + 1]
        part = part[np.isfinite(part)]
        if part.size:
            out[i] = part.mean()
    return out


def read_run(folder: Path) -> dict:
    rows = list(csv.DictReader((folder / 'episodes.csv').open()))
    if not rows:
        raise ValueError(f'{folder / "episodes.csv"} has no episodes')

    def column(name):
        return np.array([float(r[name]) if r.get(name) not in (None, '') else np.nan
                         for r in rows])
    return {'episode': column('episode'), 'return': column('return'),
            'crashed': np.array([r['outcome'] == 'crashed' for r in rows], dtype=float),
            'success': column('success'), 'epistemic_std': column('epistemic_std')}


def plot(run: dict, title: str, output: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    x = run['episode']
    axes[0].plot(x, run['return'], color='0.75', linewidth=0.6, label='episode')
    axes[0].plot(x, rolling_mean(run['return']), color='C0', label=f'last {WINDOW}')
    axes[0].axhline(200, color='0.4', linestyle=':', linewidth=0.8)
    axes[0].set_ylabel('return')
    axes[0].legend(loc='lower right')
    axes[1].plot(x, rolling_mean(run['crashed']), color='C3', label='crash rate')
    axes[1].plot(x, rolling_mean(run['success']), color='C2', label='success rate')
    axes[1].set_ylim(0, 1)
    axes[1].set_ylabel(f'rate, last {WINDOW}')
    axes[1].legend(loc='center right')
    axes[2].plot(x, run['epistemic_std'], color='0.75', linewidth=0.6)
    axes[2].plot(x, rolling_mean(run['epistemic_std']), color='C4')
    axes[2].set_ylabel('epistemic spread')
    axes[2].set_xlabel('episode')
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(output, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('run_dir', type=Path)
    parser.add_argument('--output', type=Path, default=None, help='default: RUN_DIR/curves.png')
    args = parser.parse_args(argv)
    if not (args.run_dir / 'episodes.csv').is_file():
        print(f'plot_run: {args.run_dir} has no episodes.csv (a `train` output folder?)',
              file=sys.stderr)
        return 2
    try:
        run = read_run(args.run_dir)
    except (ValueError, KeyError) as error:
        print(f'plot_run: {error}', file=sys.stderr)
        return 2
    output = args.output or args.run_dir / 'curves.png'
    plot(run, args.run_dir.name, output)
    print(f'plot_run: wrote {output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
