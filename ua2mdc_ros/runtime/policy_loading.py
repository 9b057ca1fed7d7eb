# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What a policy node flies: its file and its decision settings.

The file is a checkpoint, a crowd or an ONNX graph (the onnx backend runs without PyTorch);
the decision settings default to those its checkpoint was trained with.
"""

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np
from policies.config import UA2MDCConfig
from policies.decisions import check_decision_inputs
from policies.limits import within_bounds
from policies.registry import default_config
from policies.safety.alarm import AlarmCalibration, calibration_from_metadata
from policies.safety.shield import Shield, THRESHOLD_KEY
from ua2mdc_ros.wire.interface import check_vehicle

MODES = ('explore', 'deploy')
BACKENDS = ('torch', 'onnx')
DEFAULT_MODEL_NAME = 'ua2mdc_crowd.pt'         # the shipped decision: a crowd (safety/crowd.py)
DEFAULT_ONNX_MODEL_NAME = 'ua2mdc_crowd.onnx'  # the same crowd, exported (`export`)


def policy_path(checkpoint: str, default_name: str) -> Optional[Path]:
    """
    Return where a `checkpoint` value points.

    '' the shipped default; a file; or a shipped model by name (`ua2mdc_lander`: the single
    policy), with or without its suffix.
    """
    if not checkpoint:
        return shipped_model_path(default_name)
    path = Path(checkpoint)
    if not path.exists() and path.name == checkpoint:
        suffix = Path(default_name).suffix
        named = shipped_model_path(checkpoint if checkpoint.endswith(suffix)
                                   else checkpoint + suffix)
        if named is not None:
            return named
    return path


def shipped_model_path(name: str = DEFAULT_MODEL_NAME) -> Optional[Path]:
    """
    Find the pretrained policy shipped with the package.

    The pretrained policy installed with the package (share/ua2mdc_ros/models), or the
    checkout's models/ folder; None when neither holds it.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('ua2mdc_ros')) / 'models')
    except Exception:  # not installed through ament: fall back to the checkout
        pass
    candidates.append(Path(__file__).resolve().parents[2] / 'models')
    for folder in candidates:
        if (folder / name).exists():
            return folder / name
    return None


@dataclass
class DecisionSettings:
    """What `ros2 param set` may change while the node runs."""

    alpha: float = UA2MDCConfig.cvar_alpha          # the defaults are Table II's, written once
    ucb_lambda: float = UA2MDCConfig.ucb_lambda
    deploy_lambda: float = UA2MDCConfig.deploy_lambda
    num_candidates: int = UA2MDCConfig.num_candidates
    mode: str = 'deploy'
    shield: bool = False                # deployed decisions go through the uncertainty shield
    shield_threshold: float = 0.0       # its epistemic spread (0: not calibrated, shield off)
    shield_alpha: float = Shield.alpha
    shield_lambda: float = Shield.ucb_lambda

    def validate(self) -> None:
        for lam in (self.ucb_lambda, self.deploy_lambda):   # the checks every decision makes
            check_decision_inputs(self.alpha, lam, self.num_candidates)
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        Shield(self.shield_threshold, self.shield_alpha, self.shield_lambda)   # its checks

    def shield_rule(self) -> Optional[Shield]:
        """Return the shield in force (None: off, exploring, or no threshold)."""
        if not self.shield or self.explore or self.shield_threshold <= 0.0:
            return None
        return Shield(self.shield_threshold, self.shield_alpha, self.shield_lambda)

    @property
    def explore(self) -> bool:
        return self.mode == 'explore'


def checkpoint_decision_settings(agent) -> DecisionSettings:
    """
    Return the decision settings a policy was trained with.

    The decision settings a policy was trained with (UA2-MDC's config; a dict for the onnx
    backend), defaulting to DecisionSettings' own for what it does not set (TD3 / DDPG).
    """
    config = getattr(agent, 'config', None)
    if config is not None and not isinstance(config, dict):
        config = dataclasses.asdict(config)
    config = config or {}
    defaults = DecisionSettings()
    return DecisionSettings(
        alpha=float(config.get('cvar_alpha', defaults.alpha)),
        ucb_lambda=float(config.get('ucb_lambda', defaults.ucb_lambda)),
        deploy_lambda=float(config.get('deploy_lambda', defaults.deploy_lambda)),
        num_candidates=int(config.get('num_candidates', defaults.num_candidates)))


class LoadedPolicy(NamedTuple):
    agent: object
    version: int
    source: str           # where it came from, for the log
    untrained: bool       # freshly initialised weights
    shield_threshold: float = 0.0   # calibrated (policies/safety/shield.py); 0: not calibrated
    updates: int = 0      # the gradient updates behind its weights (0: unknown or untrained)
    alarm: Optional[AlarmCalibration] = None   # its calibrated crash alarm (safety/alarm.py)
    trainer_run: int = 0  # the trainer run whose weights these are (0: none recorded)


def load_policy(checkpoint: str, algorithm: str, obs_dim: int, action_low, action_high,
                seed: int, backend: str = 'torch') -> LoadedPolicy:
    """
    -> LoadedPolicy (agent, weights version, where it came from, untrained, ...).

    obs_dim, action_low, action_high: the vehicle's, checked against a checkpoint's (None: take
    the checkpoint's; fresh weights need them). '' means the shipped model when it exists,
    otherwise freshly initialised weights for `algorithm`; 'none' always means fresh weights
    (to train from scratch through ROS). backend 'onnx': an exported .onnx file ('' the shipped
    one), run by onnxruntime without torch.
    """
    if backend not in BACKENDS:
        raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
    if backend == 'onnx':
        return load_onnx_policy(checkpoint, obs_dim, action_low, action_high, seed)
    from policies.files.checkpoint import agent_from_checkpoint, make_agent, read_checkpoint
    path = None if checkpoint == 'none' else policy_path(checkpoint, DEFAULT_MODEL_NAME)
    if path is None:
        config = dataclasses.replace(default_config(algorithm), buffer_size=1)
        agent = make_agent(algorithm, obs_dim, action_low, action_high, config, seed)
        return LoadedPolicy(agent, 0, f'untrained {algorithm} (fresh weights)', True)
    saved = read_checkpoint(path)
    agent = agent_from_checkpoint(saved, seed=seed, buffer_size=1)
    if obs_dim is not None:
        check_vehicle(agent, obs_dim, action_low, action_high)
    metadata = saved.get('metadata', {})
    return LoadedPolicy(agent, int(metadata.get('weights_version', 0)), str(path), False,
                        float(metadata.get(THRESHOLD_KEY, 0.0)), agent.num_updates,
                        calibration_from_metadata(metadata), int(metadata.get('trainer_run', 0)))


def load_onnx_policy(checkpoint: str, obs_dim: int, action_low, action_high, seed: int):
    from ua2mdc_ros.runtime.onnx_policy import OnnxPolicy
    if checkpoint == 'none':
        raise ValueError('the onnx backend flies exported weights: give checkpoint:=FILE.onnx '
                         '(fresh weights need backend:=torch)')
    path = policy_path(checkpoint, DEFAULT_ONNX_MODEL_NAME)
    if path is None or not path.is_file():
        raise ValueError(f'no ONNX policy at {path or DEFAULT_ONNX_MODEL_NAME!r}; make one with '
                         '`ros2 run ua2mdc_ros export CHECKPOINT OUT.onnx`')
    policy = OnnxPolicy(path, seed=seed)
    if obs_dim is not None:
        check_vehicle(policy, obs_dim, action_low, action_high)
    return LoadedPolicy(policy, policy.weights_version, f'{path} (onnx backend)', False,
                        alarm=policy.alarm)


def check_command_fits(command, low, high, name: str) -> np.ndarray:
    """Return a command of the vehicle's size, finite and within its bounds, or ValueError."""
    array = np.asarray(command, dtype=np.float32).reshape(-1)
    if not within_bounds(array, low, high):
        raise ValueError(f'{name} {array.tolist()} does not fit the vehicle: '
                         f'{np.size(low)} values within {np.asarray(low).tolist()}..'
                         f'{np.asarray(high).tolist()}')
    return array


def flies_fresh_weights(checkpoint: str, backend: str) -> bool:
    """Whether load_policy would build fresh weights (no checkpoint to take the sizes from)."""
    return backend == 'torch' and (checkpoint == 'none' or
                                   (checkpoint == '' and shipped_model_path() is None))
