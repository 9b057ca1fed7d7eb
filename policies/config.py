# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Hyperparameters: one frozen dataclass per algorithm. Defaults follow the papers.

UA2-MDC defaults are Table II of the paper. Where the paper is silent the standard choice is
taken and marked "not in the paper".
"""

import dataclasses
from dataclasses import dataclass
import math
from typing import Tuple, Union


@dataclass(frozen=True)
class UA2MDCConfig:
    """UA2-MDC (Table II)."""

    buffer_size: int = 1_000_000        # memory size T
    gamma: float = 0.99                 # discount factor
    hidden_sizes: Tuple[int, ...] = (256, 256)  # hidden layer widths, actor and critics
    num_quantiles: int = 16             # N, quantiles per critic
    batch_size: int = 128               # K, samples per minibatch
    actor_lr: float = 5e-4              # beta_1, the actor's Adam learning rate
    critic_lr: float = 5e-4             # beta_2, the critics' Adam learning rate
    num_critics: int = 5                # M, distributional critics in the ensemble
    num_candidates: int = 5             # candidates per decision; the paper uses M
    ucb_lambda: float = 1.0             # lambda of eq. (9) while exploring (training)
    deploy_lambda: float = 0.0          # lambda when deployed: 0 = pure CVaR, < 0 = pessimistic
    mask_probability: float = 0.75      # p of the Bernoulli bootstrap masks
    cvar_alpha: float = 0.25            # CVaR level alpha
    kappa: float = 1.0                  # quantile Huber threshold (QR-DQN's choice)
    tau: float = 0.005                  # soft target update rate: not in the paper
    noise_sigma0: float = 0.5           # NoisyNet factorised sigma_0 (Fortunato et al.)
    learning_starts: int = 128          # transitions stored before updates begin
    # risk-conditioned (not in the paper; off by default): one actor and critic ensemble for
    # every CVaR level, alpha an input of both, drawn per sample ~ Uniform[risk_alpha_min, 1]
    risk_conditioned: bool = False      # train for a range of alpha (Choi et al., 2021)
    risk_alpha_min: float = 0.05        # the lowest alpha a risk-conditioned agent learns

    def __post_init__(self):
        _check_common(self)
        _check(self.num_quantiles >= 1, 'num_quantiles must be >= 1')
        _check(self.num_critics >= 1, 'num_critics must be >= 1')
        _check(self.num_candidates >= 1, 'num_candidates must be >= 1')
        _check(0.0 < self.mask_probability <= 1.0, 'mask_probability must lie in (0, 1]')
        _check(0.0 < self.cvar_alpha <= 1.0, 'cvar_alpha must lie in (0, 1]')
        _check(0.0 < self.risk_alpha_min <= 1.0, 'risk_alpha_min must lie in (0, 1]')
        _check(self.kappa > 0.0, 'kappa must be > 0')


@dataclass(frozen=True)
class TD3Config:
    """TD3 (Fujimoto et al., 2018). DDPG is this with one critic, no delay, no smoothing."""

    buffer_size: int = 1_000_000
    gamma: float = 0.99
    hidden_sizes: Tuple[int, ...] = (256, 256)
    batch_size: int = 128
    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    num_critics: int = 2                # twin critics; min over them in the target
    policy_delay: int = 2               # critic updates per actor and target update
    target_policy_noise: float = 0.2    # target policy smoothing noise std (unit actions)
    target_noise_clip: float = 0.5      # that noise clipped to +- this (unit actions)
    exploration_noise: float = 0.1      # Gaussian action noise std (unit actions)
    tau: float = 0.005
    learning_starts: int = 128          # uniform random actions before this many steps

    def __post_init__(self):
        _check_common(self)
        _check(self.num_critics >= 1, 'num_critics must be >= 1')
        _check(self.policy_delay >= 1, 'policy_delay must be >= 1')
        _check(self.exploration_noise >= 0.0, 'exploration_noise must be >= 0')


def ddpg_config(**overrides) -> TD3Config:
    """DDPG (Lillicrap et al., 2015) in TD3's code: one critic, actor every step, no smoothing."""
    settings = {'num_critics': 1, 'policy_delay': 1, 'target_policy_noise': 0.0,
                'target_noise_clip': 0.0}
    settings.update(overrides)
    return TD3Config(**settings)


AgentConfig = Union[UA2MDCConfig, TD3Config]


def field_meanings(config_classes) -> dict:
    """
    Return each hyperparameter's meaning, by name, for `train --help`.

    Read from the comments beside the configuration classes' fields (the one place they are
    written), the first class's first.
    """
    import inspect
    import re
    meanings = {}
    for cls in config_classes:
        for line in inspect.getsource(cls).splitlines():
            match = re.match(r'\s+(\w+): [^#]*#\s*(.+)$', line)
            if match and match[1] not in meanings:
                meanings[match[1]] = match[2].strip()
    return meanings


def config_to_dict(config: AgentConfig) -> dict:
    """Plain types only (tuples -> lists), so a checkpoint loads with weights_only=True."""
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(config).items()}


# what a configuration read from outside (a file, a message) may ask for, checked before
# anything is allocated: a few bytes of config must not make a node allocate gigabytes
LIMITS = {'hidden_size': 4096, 'hidden_layers': 8, 'ensemble': 64, 'num_quantiles': 1024,
          'num_candidates': 1024, 'buffer_size': 100_000_000}


def config_from_fields(cls, algorithm: str, values: dict) -> AgentConfig:
    """Return a configuration of class cls read from outside, type- and range-checked."""
    if not isinstance(values, dict):
        raise ValueError(f'config must be a mapping, got {type(values).__name__}')
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(fields)
    if unknown:
        raise ValueError(f'unknown {algorithm} hyperparameters: {sorted(unknown)}')
    fixed = {}
    for name, value in values.items():
        default = fields[name].default
        if name == 'hidden_sizes':
            if not isinstance(value, (list, tuple)) or not 1 <= len(value) <= \
                    LIMITS['hidden_layers'] or not all(_is_int(h) and 1 <= h <=
                                                       LIMITS['hidden_size'] for h in value):
                raise ValueError(f'hidden_sizes must be 1-{LIMITS["hidden_layers"]} integers in '
                                 f'[1, {LIMITS["hidden_size"]}], got {value!r}'[:200])
            value = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f'{name} must be true or false, got {value!r}'[:200])
        elif isinstance(default, int):
            if not _is_int(value):
                raise ValueError(f'{name} must be an integer, got {value!r}'[:200])
        elif isinstance(default, float):
            if not (_is_int(value) or isinstance(value, float)) or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}'[:200])
            value = float(value)
        fixed[name] = value
    for name, limit in (('num_critics', LIMITS['ensemble']),
                        ('num_quantiles', LIMITS['num_quantiles']),
                        ('num_candidates', LIMITS['num_candidates']),
                        ('buffer_size', LIMITS['buffer_size'])):
        if name in fixed and fixed[name] > limit:
            raise ValueError(f'{name} {fixed[name]} is beyond {limit}')
    return cls(**fixed)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _check_common(config) -> None:
    _check(config.buffer_size >= 1, 'buffer_size must be >= 1')
    _check(0.0 <= config.gamma <= 1.0, 'gamma must lie in [0, 1]')
    _check(len(config.hidden_sizes) >= 1 and all(h >= 1 for h in config.hidden_sizes),
           'hidden_sizes must be positive')
    _check(config.batch_size >= 1, 'batch_size must be >= 1')
    _check(config.actor_lr > 0.0 and config.critic_lr > 0.0, 'learning rates must be > 0')
    _check(0.0 < config.tau <= 1.0, 'tau must lie in (0, 1]')
    _check(config.learning_starts >= 1, 'learning_starts must be >= 1')
