# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What the trainer's learner process is started with: its parameters, written once.

trainer_node declares LEARNER_PARAMETERS beside its own and starts the learner with their
values (`learner_settings`); a learner started outside ROS (the tests, the benches) takes the
same defaults from here.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

from policies.cpu import PRECISIONS
from policies.limits import MAX_OBS_DIM
from policies.registry import algorithm_names
from ua2mdc_ros.ros.parameters import Parameter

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
    Parameter('checkpoint_dir', 'trainer_checkpoints', 'folder for `latest.pt`, `best.pt` (the '
              'best window of 100 training episodes) and `resume.pt` (`none` or "": none)'),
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
    if chosen['checkpoint_dir'] in ('', 'none'):
        chosen['checkpoint_dir'] = None
    return LearnerSettings(key=key, **chosen)
