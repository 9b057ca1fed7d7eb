# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Per-episode training scalars, ROS-free: the rates over recent episodes and TensorBoard.

`train` writes these scalars to episodes.csv and, with --tensorboard DIR, to TensorBoard event
files under the same names; `trainer_node` (parameter tensorboard_dir) writes them too.

    tensorboard --logdir DIR
"""

from collections import deque
import csv
import math
from pathlib import Path
from typing import Dict, Optional

# scalar name (= the episodes.csv column) -> what it is
SCALARS = {
    'return': 'episode return',
    'steps': 'episode length in env steps',
    'success_rate_100': 'share of successful landings over the last 100 episodes',
    'crash_rate_100': 'share of crashes over the last 100 episodes',
    'critic_loss': "mean critic loss over the episode's updates",
    'actor_loss': "mean actor loss over the episode's updates",
    'cvar_mean': "mean over decisions of the chosen action's mean CVaR (TD3/DDPG: mean Q)",
    'epistemic_std': 'mean over decisions of the std of CVaR across critics',
    'steps_per_s': 'env steps (each with its update) per second of wall time',
}


def outcome_rates(episodes) -> Dict[str, float]:
    """
    Return episodes' count, success rate and crash rate: the one way every log computes them.

    episodes: [(outcome, success)], outcome as the vehicle reports it ('crashed', ...).
    """
    episodes = list(episodes)
    n = len(episodes)
    return {'episodes_recent': n,
            'success_rate': sum(bool(s) for _, s in episodes) / n if n else 0.0,
            'crash_rate': sum(o == 'crashed' for o, _ in episodes) / n if n else 0.0}


class OutcomeWindow:
    """Success and crash rates over the last `size` episodes."""

    def __init__(self, size: int = 100):
        self.recent = deque(maxlen=size)

    def add(self, outcome: str, success: bool) -> None:
        self.recent.append((outcome, bool(success)))

    def rates(self) -> dict:
        rates = outcome_rates(self.recent)
        return {'success_rate_100': rates['success_rate'], 'crash_rate_100': rates['crash_rate']}


class TensorBoardLog:
    """The SCALARS of each episode, to TensorBoard event files in log_dir (step = episode)."""

    def __init__(self, log_dir):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as error:
            raise RuntimeError('TensorBoard logging needs the tensorboard package '
                               '(pip install tensorboard)') from error
        self.writer = SummaryWriter(log_dir=str(log_dir))

    def log(self, episode: int, values: dict) -> None:
        for name in SCALARS:
            value = _number(values.get(name))
            if value is not None:
                self.writer.add_scalar(name, value, episode)
        self.writer.flush()

    def log_validation(self, episode: int, validation) -> None:
        """Log a validation's crashes, successes and mean return per scenario (validation/)."""
        for name in ('variable', 'extreme'):
            score = getattr(validation, name)
            for key, value in (('crashes', score.crashes), ('successes', score.successes),
                               ('mean_return', score.mean_return)):
                self.writer.add_scalar(f'validation/{name}_{key}', value, episode)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def _number(value) -> Optional[float]:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


class DecisionMeans:
    """
    The trainer's view of an episode (trainer_node with tensorboard_dir).

    The policy's decisions (/ua2mdc/uncertainty) since the last end event, and the episode's wall
    time.
    """

    def __init__(self, clock):
        self.clock = clock
        self.started = clock()
        self.sums = {'cvar_mean': 0.0, 'epistemic_std': 0.0}
        self.count = 0

    def add(self, values: dict) -> None:
        for key in self.sums:
            self.sums[key] += float(values[key])
        self.count += 1

    def end_episode(self, event: dict, metrics: dict, rates: dict) -> dict:
        """Return the SCALARS of the episode that `event` ends; start the next one."""
        elapsed = self.clock() - self.started
        steps = _number(event.get('steps'))
        row = {'return': event.get('return'), 'steps': steps, **rates,
               'critic_loss': metrics.get('losses/critic'),
               'actor_loss': metrics.get('losses/actor'),
               'steps_per_s': steps / elapsed if steps and elapsed > 0 else None}
        if self.count:
            row.update({k: v / self.count for k, v in self.sums.items()})
        self.__init__(self.clock)
        return row


class CsvLog:
    """
    A run's CSV log (episodes.csv, validation.csv), flushed every row.

    So a long run's log is readable while it runs. A resumed run keeps the rows up to the
    episode it resumes at and drops any written after that (they will be written again).
    """

    def __init__(self, path: Path, fields, keep_through_episode: int):
        rows = []
        if keep_through_episode and path.exists():
            with path.open(newline='') as f:
                rows = [row for row in csv.DictReader(f)
                        if int(row['episode']) <= keep_through_episode]
        self.kept_rows = rows
        self.file = path.open('w', newline='')
        self.writer = csv.DictWriter(self.file, fieldnames=fields)
        self.writer.writeheader()
        self.writer.writerows(rows)
        self.file.flush()

    def write(self, row: dict) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()
