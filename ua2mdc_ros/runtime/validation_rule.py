# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The validation rule: which validation is best, and when a run is safe (fixed before any run).

- best.pt: the validation with the fewest crashes over both scenarios; ties go to more
  successes, then to the higher mean return; a later validation must be strictly better to
  replace it.
- safe (`train --until-safe`): no crash in either scenario and at least 90 % successes in each;
  training stops after SAFE_IN_A_ROW safe validations in a row.

ROS-free, so that `train` and a trainer node keep best.pt by the one rule. A trainer whose
vehicles fly no validation episodes keeps best.pt by a weaker rule, TrainingWindowTracker's.
"""

from collections import deque
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

SAFE_SUCCESS_RATE = 0.9   # per scenario, with no crash at all
SAFE_IN_A_ROW = 2
DEFAULT_VALIDATE_EVERY = 50
DEFAULT_VALIDATION_EPISODES = 50   # 25 variable-wind + 25 extreme-wind
# validation.csv's columns
FIELDS = ('episode', 'variable_crashes', 'variable_successes', 'variable_return',
          'extreme_crashes', 'extreme_successes', 'extreme_return', 'episodes_per_scenario',
          'safe', 'best')


@dataclass(frozen=True)
class ScenarioScore:
    crashes: int
    successes: int
    mean_return: float


@dataclass(frozen=True)
class Validation:
    """One validation: the training episode it followed and each scenario's score."""

    episode: int
    episodes_per_scenario: int
    variable: ScenarioScore
    extreme: ScenarioScore

    @property
    def crashes(self) -> int:
        return self.variable.crashes + self.extreme.crashes

    @property
    def successes(self) -> int:
        return self.variable.successes + self.extreme.successes

    def ranking(self) -> tuple:
        """Larger is better: fewest crashes, then most successes, then the higher mean return."""
        mean_return = (self.variable.mean_return + self.extreme.mean_return) / 2
        return (-self.crashes, self.successes, mean_return)

    def safe(self) -> bool:
        needed = SAFE_SUCCESS_RATE * self.episodes_per_scenario
        return all(score.crashes == 0 and score.successes >= needed
                   for score in (self.variable, self.extreme))

    def row(self, best: bool) -> dict:
        row = {'episode': self.episode, 'episodes_per_scenario': self.episodes_per_scenario,
               'safe': int(self.safe()), 'best': int(best)}
        for name in ('variable', 'extreme'):
            score = getattr(self, name)
            row.update({f'{name}_crashes': score.crashes, f'{name}_successes': score.successes,
                        f'{name}_return': f'{score.mean_return:.3f}'})
        return row

    def summary(self) -> str:
        n = self.episodes_per_scenario
        return ' | '.join(f'{name} crashes {s.crashes}/{n} successes {s.successes}/{n} '
                          f'return {s.mean_return:.0f}'
                          for name, s in (('variable', self.variable), ('extreme', self.extreme)))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'Validation':
        return cls(int(data['episode']), int(data['episodes_per_scenario']),
                   ScenarioScore(**data['variable']), ScenarioScore(**data['extreme']))


def score(records) -> ScenarioScore:
    return ScenarioScore(crashes=sum(r.outcome == 'crashed' for r in records),
                         successes=sum(bool(r.success) for r in records),
                         mean_return=float(np.mean([r.episode_return for r in records])))


class ValidationTracker:
    """The best validation so far and the run of safe ones: what resume.pt keeps of validation."""

    def __init__(self):
        self.best: Optional[Validation] = None
        self.safe_in_a_row = 0

    def add(self, validation: Validation) -> bool:
        """Take a validation in; True if it is the new best."""
        self.safe_in_a_row = self.safe_in_a_row + 1 if validation.safe() else 0
        if self.best is None or validation.ranking() > self.best.ranking():
            self.best = validation
            return True
        return False

    @property
    def safe_enough(self) -> bool:
        return self.safe_in_a_row >= SAFE_IN_A_ROW

    def state_dict(self) -> dict:
        return {'best': None if self.best is None else self.best.to_dict(),
                'safe_in_a_row': self.safe_in_a_row}

    def load_state_dict(self, state: dict) -> None:
        self.best = None if state['best'] is None else Validation.from_dict(state['best'])
        self.safe_in_a_row = int(state['safe_in_a_row'])


TRAINING_WINDOW = 100   # episodes the weaker rule judges together


class TrainingWindowTracker:
    """
    The weaker rule: best.pt by the outcomes of the last TRAINING_WINDOW training episodes.

    For a trainer whose vehicles fly no validation episodes (through ROS, today). Once that
    many episodes have ended, the window with the fewest crashes, then the most successes, is
    the best; a later window must be strictly better. Weaker than validation: the episodes were
    flown exploring, by weights that changed while they flew, and the weights kept are those
    of the window's last episode.
    """

    def __init__(self, window: int = TRAINING_WINDOW):
        self.recent = deque(maxlen=window)   # (crashed, success) of the last episodes
        self.episodes = 0
        self.best: Optional[dict] = None      # episode, crashes, successes, window

    def add(self, crashed: bool, success: bool) -> bool:
        """Take an episode's outcome in; True if the window is now the best one."""
        self.recent.append((bool(crashed), bool(success)))
        self.episodes += 1
        if len(self.recent) < self.recent.maxlen:
            return False
        crashes = sum(c for c, _ in self.recent)
        successes = sum(s for _, s in self.recent)
        if self.best is not None and \
                (-crashes, successes) <= (-self.best['crashes'], self.best['successes']):
            return False
        self.best = {'episode': self.episodes, 'crashes': crashes, 'successes': successes,
                     'window': len(self.recent)}
        return True

    def state_dict(self) -> dict:
        return {'recent': [list(r) for r in self.recent], 'episodes': self.episodes,
                'best': self.best, 'window': self.recent.maxlen}

    def load_state_dict(self, state: dict) -> None:
        self.recent = deque((tuple(r) for r in state['recent']), maxlen=int(state['window']))
        self.episodes = int(state['episodes'])
        self.best = state['best']


def how_best_is_kept(settings, checkpoint_dir: str) -> str:
    """Say by which rule a trainer keeps best.pt (settings: its LearnerSettings)."""
    weaker = (f'the weights after the best window of {TRAINING_WINDOW} training episodes '
              '(fewest crashes, then most successes), a weaker rule than validation')
    if not settings.validate_every:
        return f'best.pt in {checkpoint_dir}: {weaker} (validate_every 0: no validation)'
    return (f'best.pt in {checkpoint_dir}: by a validation of {settings.validation_episodes} '
            f'episodes every {settings.validate_every} training episodes when a vehicle can '
            'fly them; until then, ' + weaker +
            (f'; training stops once {SAFE_IN_A_ROW} validations in a row are safe'
             if settings.until_safe else ''))
