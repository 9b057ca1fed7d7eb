# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The one list of algorithms: name -> configuration and agent class.

    from policies.registry import algorithm_names, algorithm_spec
    spec = algorithm_spec('td3')
    agent = spec.agent_class()(spec.default_config(batch_size=64), obs_dim, low, high, seed)

Checkpoints, the command line and the nodes all read it. Importing this module does not import
torch (the agent classes are imported when asked for), so a node that never trains, such as
policy_node with the onnx backend, can list the algorithms without PyTorch.

Everything that varies with an algorithm sits behind its spec: its configuration class and
defaults, its agent class (update, act, parameter estimate, exported decision graph) and the
decision settings it takes. A new algorithm is one module and one `register_algorithm` call
(test/test_toy_algorithm.py flies one through checkpoints, the policy runtime, export and
evaluate) and reaches `train --algorithm`, the nodes' `algorithm` parameter and the
parameter docs: they all ask `algorithm_names()` when they need the list, never at import.
"""

import importlib
from typing import Callable, NamedTuple, Tuple

from policies.config import (AgentConfig, config_from_fields, ddpg_config, field_meanings,
                             TD3Config, UA2MDCConfig)


RISK_SETTINGS = ('alpha', 'ucb_lambda', 'num_candidates')   # a risk-aware decision's


class AlgorithmSpec(NamedTuple):
    name: str
    description: str
    config_class: type                 # what its checkpoint's config is read back into
    default_config: Callable           # (**overrides) -> its configuration
    agent_path: str                    # 'module:Class' of its agent
    # what its act() takes per decision beyond (obs, explore): RISK_SETTINGS for a risk-aware
    # one (CVaR level, lambda, candidates; the uncertainty shield needs them), 'random_warmup'
    # for one that explores uniformly while its weights are untrained
    decision_settings: Tuple[str, ...] = ()

    @property
    def risk_aware(self) -> bool:
        return set(RISK_SETTINGS) <= set(self.decision_settings)

    def agent_class(self):
        module, name = self.agent_path.split(':')
        return getattr(importlib.import_module(module), name)


_SPECS = (
    AlgorithmSpec('ua2mdc', 'UA2-MDC: noisy actor, M bootstrapped quantile critics (Table II)',
                  UA2MDCConfig, UA2MDCConfig, 'policies.ua2mdc:UA2MDC', RISK_SETTINGS),
    AlgorithmSpec('td3', 'TD3 (Fujimoto et al., 2018)', TD3Config, TD3Config,
                  'policies.td3:TD3', ('random_warmup',)),
    AlgorithmSpec('ddpg', "DDPG (Lillicrap et al., 2015) in TD3's code: one critic, no delay",
                  TD3Config, ddpg_config, 'policies.td3:TD3', ('random_warmup',)),
)
REGISTRY = {spec.name: spec for spec in _SPECS}


def algorithm_names() -> Tuple[str, ...]:
    """Return the registered algorithms' names, the built-in ones first (read when needed)."""
    return tuple(REGISTRY)


def register_algorithm(spec: AlgorithmSpec) -> None:
    """Add an algorithm to the registry (ValueError if its name is taken by another spec)."""
    if REGISTRY.get(spec.name, spec) != spec:
        raise ValueError(f'algorithm {spec.name!r} is registered already')
    REGISTRY[spec.name] = spec


def algorithm_spec(name: str) -> AlgorithmSpec:
    """Return the registered algorithm called `name` (ValueError naming the choices otherwise)."""
    if name not in REGISTRY:
        raise ValueError(f'unknown algorithm {name!r}: choose one of {", ".join(REGISTRY)}')
    return REGISTRY[name]


def config_meanings() -> dict:
    """Return each hyperparameter's meaning over the registered configurations, for --help."""
    return field_meanings(spec.config_class for spec in REGISTRY.values())


def decision_settings_of(decider) -> Tuple[str, ...]:
    """
    Return what a decider's act() takes per decision beyond (obs, explore).

    Its own `decision_settings` where it declares them (a crowd, policies/safety/crowd.py, takes
    none;
    the ONNX backend reads them from the exported file), else its algorithm's.
    """
    own = getattr(decider, 'decision_settings', None)
    if own is not None:
        return tuple(own)
    return algorithm_spec(decider.algorithm).decision_settings


def default_config(algorithm: str, **overrides) -> AgentConfig:
    """Return the default configuration of a registered algorithm, with field overrides."""
    return algorithm_spec(algorithm).default_config(**overrides)


def config_from_dict(algorithm: str, values: dict) -> AgentConfig:
    """Return the configuration saved in a checkpoint, type- and range-checked (ValueError)."""
    return config_from_fields(algorithm_spec(algorithm).config_class, algorithm, values)
