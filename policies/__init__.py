# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
ROS-free learning core of ua2mdc_ros: UA2-MDC, TD3 and DDPG.

Importing this package never imports rclpy, and imports torch only when a name that needs it
is used (`policies.decisions` stays torch-free, for the ONNX policy backend).
"""

import importlib

_WHERE = {
    'DecisionDiagnostics': 'policies.decisions', 'OffPolicyAgent': 'policies.agent',
    'ReplayBuffer': 'policies.buffer', 'ReplaySamples': 'policies.buffer',
    'Transition': 'policies.buffer', 'load_agent': 'policies.files.checkpoint',
    'make_agent': 'policies.files.checkpoint', 'read_checkpoint': 'policies.files.checkpoint',
    'save_checkpoint': 'policies.files.checkpoint', 'TD3Config': 'policies.config',
    'UA2MDCConfig': 'policies.config', 'ddpg_config': 'policies.config',
    'default_config': 'policies.registry', 'seed_everything': 'policies.seeding',
    'TD3': 'policies.td3', 'UA2MDC': 'policies.ua2mdc',
}
__all__ = sorted(_WHERE)


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(_WHERE[name]), name)
