# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""What the working tree leaves out, and how to get each back."""

# the last commit whose tree still holds the flight logs and every per-episode row
LAST_FULL_TREE = 'f5c4a420d08d'


def left_out_section() -> list:
    """Return the section that says what regenerates and is not in the tree."""
    return [
        '## What the tree leaves out, and how to get it back', '',
        'The repository keeps the logs, configs, checkpoints and evaluations that a table reads. '
        'What regenerates, or no table reads, stays out of the tree (the history keeps what '
        'was once committed):', '',
        "- **Flight logs** (`alarm/<name>/*_flights.npz`, the crash alarm's raw data): fly them "
        'again, deterministically, with the `evaluate --flight-log` commands at the top of '
        '`scripts/fit_alarm.py` (the seeds are `sim_bridge.episode_seeds`), or take the '
        f'committed ones from the history: `git show {LAST_FULL_TREE}:results/alarm/<name>/'
        'calibration_flights.npz > calibration_flights.npz`.',
        '- **Per-episode rows** of evaluations no table pairs episode by episode (the `episodes` '
        'field of the selection flights, the alpha runs, the alarm reports and the shipped '
        'training runs): each file keeps its totals and its `evaluation_seeds`, so '
        '`python -m ua2mdc_ros.tools.evaluate <checkpoint> --seed <seed>` flies the same '
        f'episodes again; or `git show {LAST_FULL_TREE}:<path>` gives the file with its rows.',
        '- **Training state** (`resume.pt`, replay memories) never enters git: '
        "`scripts/run_experiments.py --park` moves an unfinished run's state to the user's "
        'cache folder (`$XDG_CACHE_HOME` or `~/.cache`, `ua2mdc_ros/parked/`), and a run whose '
        'state is gone restarts from its first episode.', '']
