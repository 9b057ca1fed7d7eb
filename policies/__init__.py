"""ROS-free learning core of ua2mdc_ros: UA2-MDC, TD3 and DDPG.

Importing this package never imports rclpy.
"""

from policies.agent import DecisionDiagnostics, OffPolicyAgent
from policies.buffer import ReplayBuffer, ReplaySamples, Transition
from policies.checkpoint import (load_agent, make_agent, read_checkpoint, save_checkpoint)
from policies.config import TD3Config, UA2MDCConfig, ddpg_config, default_config
from policies.seeding import seed_everything
from policies.td3 import TD3
from policies.ua2mdc import UA2MDC

__all__ = [
    'DecisionDiagnostics', 'OffPolicyAgent', 'ReplayBuffer', 'ReplaySamples', 'Transition',
    'load_agent', 'make_agent', 'read_checkpoint', 'save_checkpoint', 'TD3Config',
    'UA2MDCConfig', 'ddpg_config', 'default_config', 'seed_everything', 'TD3', 'UA2MDC',
]
