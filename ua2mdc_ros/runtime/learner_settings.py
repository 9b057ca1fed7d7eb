# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What the trainer's learner process is started with: its parameters, written once.

trainer_node declares LEARNER_PARAMETERS beside its own and starts the learner with their
values (`learner_settings`); a learner started outside ROS (the tests, the benches) takes the
same defaults from here.
"""

from dataclasses import dataclass
import json
from typing import Optional, Tuple

from policies.cpu import PRECISIONS
from policies.limits import MAX_OBS_DIM
from policies.registry import algorithm_names
from ua2mdc_ros.ros.parameters import Parameter
from ua2mdc_ros.runtime.validation_rule import (DEFAULT_VALIDATE_EVERY,
                                                DEFAULT_VALIDATION_EPISODES, SAFE_IN_A_ROW)

LEARNER_PARAMETERS = (
    Parameter('algorithm', 'ua2mdc', 'a registered algorithm, with its defaults (Table II for '
              'ua2mdc)', choices=algorithm_names),
    Parameter('observation_size', 8, 'the observation size every vehicle must have (checked '
              'per vehicle, and against `resume.pt` at start)', 1, MAX_OBS_DIM),
    Parameter('action_low', [-1.0, -1.0], 'command lower bounds every vehicle must have'),
    Parameter('action_high', [1.0, 1.0], 'command upper bounds every vehicle must have'),
    Parameter('max_updates_owed', 10_000.0, 'owed updates beyond this are forgone and counted '
              '(`updates_forgone`, diagnostics WARN): vehicles faster than the learner should '
              'be paced', 1.0, 1e12),
    Parameter('updates_per_transition', 1.0, 'gradient updates owed per stored transition',
              0.0, 64.0),
    Parameter('publish_every_updates', 250, 'ship weights after this many updates', 1,
              10_000_000),
    Parameter('checkpoint_every_updates', 5000, 'write `latest.pt` and `resume.pt` this often '
              '(and at shutdown)', 1, 100_000_000),
    Parameter('checkpoint_every_s', 300.0, 'and at least this often (seconds) while learning',
              1.0, 1e6),
    Parameter('overwrite_checkpoints', False, "let a fresh start overwrite a trained run's "
              'files in `checkpoint_dir` (refused otherwise)'),
    Parameter('checkpoint_dir', 'trainer_checkpoints', 'folder for `latest.pt`, `best.pt` (by '
              'validation; without one, the best window of 100 training episodes), '
              '`validation.csv` and `resume.pt` (`none` or "": none)'),
    Parameter('validate_every', DEFAULT_VALIDATE_EVERY, 'ask a vehicle that can for validation '
              'episodes every this many training episodes (0: never)', 0, 1_000_000),
    Parameter('validation_episodes', DEFAULT_VALIDATION_EPISODES, 'episodes per validation: '
              'half in normal conditions, half in the hardest (an even number)', 2, 10_000),
    Parameter('until_safe', False, f'stop training once {SAFE_IN_A_ROW} validations in a row are '
              'safe (no crash, >= 90 % successes in each half), and ask the vehicles to stop'),
    Parameter('config', '', "the algorithm's hyperparameters that differ from its defaults, as "
              'a JSON object (`{"cvar_alpha": 0.1}`; `train --help` lists them); a fresh start '
              'only'),
    Parameter('resume', True, 'continue from `checkpoint_dir/resume.pt` when present'),
    Parameter('buffer_size', 1_000_000, 'replay memory T', 1, 100_000_000),
    Parameter('precision', 'auto', "the updates' matmuls: `bf16` where the CPU has native "
              'bf16 (`auto`), or `fp32` / `bf16`; weights, losses and the policy stay float32; '
              'a resumed run keeps its own', choices=PRECISIONS),
    Parameter('initial_checkpoint', '', 'start from these weights (and their algorithm) when '
              'not resuming'),
    Parameter('seed', 0, 'seed of initialisation, masks and sampling'),
)


@dataclass(frozen=True)
class LearnerSettings:
    """The learner parameters' values, and the key that signs the weights."""

    key: bytes                          # handed over the spawn pipe, never a parameter
    algorithm: str
    observation_size: int
    action_low: Tuple[float, ...]
    action_high: Tuple[float, ...]
    max_updates_owed: float
    updates_per_transition: float
    publish_every_updates: int
    checkpoint_every_updates: int
    checkpoint_every_s: float
    overwrite_checkpoints: bool
    checkpoint_dir: Optional[str]       # None: no checkpoints ('' or 'none' as a parameter)
    resume: bool
    buffer_size: int
    validate_every: int
    validation_episodes: int
    until_safe: bool
    config: str                         # JSON: overrides of the algorithm's defaults
    precision: str                      # policies.cpu.PRECISIONS; a resumed run keeps its own
    initial_checkpoint: str
    seed: int

    @property
    def shape(self):
        """Return the sizes and bounds the learner learns: every vehicle's must be these."""
        from ua2mdc_ros.runtime.vehicle_intake import LearnerShape
        return LearnerShape(self.observation_size, len(self.action_low), list(self.action_low),
                            list(self.action_high))


def learner_settings(key: bytes, **values) -> LearnerSettings:
    """Return the settings: the values given (checked as the parameters are), defaults else."""
    spec = {p.name: p for p in LEARNER_PARAMETERS}
    unknown = set(values) - set(spec)
    if unknown:
        raise ValueError(f'unknown learner settings: {sorted(unknown)}')
    chosen = {name: p.check(values[name]) if name in values else p.default
              for name, p in spec.items()}
    chosen['action_low'] = tuple(chosen['action_low'])
    chosen['action_high'] = tuple(chosen['action_high'])
    config_overrides(chosen['config'])   # a mistake is one line now, not in the learner
    if chosen['validation_episodes'] % 2:
        raise ValueError('validation_episodes must be even (half in each condition), got '
                         f"{chosen['validation_episodes']}")
    if chosen['checkpoint_dir'] in ('', 'none'):
        chosen['checkpoint_dir'] = None
    return LearnerSettings(key=key, **chosen)


def config_overrides(text: str) -> dict:
    """Return the `config` parameter's overrides (ValueError unless a JSON object)."""
    if not text.strip():
        return {}
    try:
        overrides = json.loads(text)
    except ValueError:
        raise ValueError('config must be a JSON object such as {"cvar_alpha": 0.1}, got '
                         f'{text[:80]!r}') from None
    if not isinstance(overrides, dict):
        raise ValueError(f'config must be a JSON object, got {text[:80]!r}')
    return overrides
