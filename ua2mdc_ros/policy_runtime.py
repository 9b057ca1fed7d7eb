"""The policy node's logic, ROS-free: decisions, run-time settings, weight hot-swap, health.

Torch is imported only by the torch backend's functions, so a policy node with the onnx
backend (ua2mdc_ros.onnx_policy) runs without PyTorch installed.
"""

import collections
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

from policies.config import config_to_dict, default_config
from policies.diagnostics import DecisionDiagnostics

MODES = ('explore', 'deploy')
BACKENDS = ('torch', 'onnx')
DEFAULT_MODEL_NAME = 'ua2mdc_lander.pt'
DEFAULT_ONNX_MODEL_NAME = 'ua2mdc_lander.onnx'  # the same policy, exported (`export`)


def shipped_model_path(name: str = DEFAULT_MODEL_NAME) -> Optional[Path]:
    """The pretrained policy installed with the package (share/ua2mdc_ros/models), or the
    checkout's models/ folder; None when neither holds it."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('ua2mdc_ros')) / 'models')
    except Exception:  # not installed through ament: fall back to the checkout
        pass
    candidates.append(Path(__file__).resolve().parents[1] / 'models')
    for folder in candidates:
        if (folder / name).exists():
            return folder / name
    return None


@dataclass
class DecisionSettings:
    """What `ros2 param set` may change while the node runs."""

    alpha: float = 0.25
    ucb_lambda: float = 1.0
    deploy_lambda: float = 0.0
    num_candidates: int = 5
    mode: str = 'deploy'

    def validate(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f'alpha must lie in (0, 1], got {self.alpha}')
        if self.num_candidates < 1:
            raise ValueError(f'num_candidates must be >= 1, got {self.num_candidates}')
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        if not (math.isfinite(self.ucb_lambda) and math.isfinite(self.deploy_lambda)):
            raise ValueError('lambdas must be finite')

    @property
    def explore(self) -> bool:
        return self.mode == 'explore'

    @property
    def lambda_in_force(self) -> float:
        return self.ucb_lambda if self.explore else self.deploy_lambda


def load_policy(checkpoint: str, algorithm: str, obs_dim: int, action_low, action_high,
                seed: int, backend: str = 'torch') -> Tuple[object, int, str]:
    """-> (agent, weights version, where it came from). '' means the shipped model when it
    exists, otherwise freshly initialised weights for `algorithm`; 'none' always means fresh
    weights (to train from scratch through ROS). backend 'onnx': an exported .onnx file ('' the
    shipped one), run by onnxruntime without torch."""
    if backend not in BACKENDS:
        raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
    if backend == 'onnx':
        return load_onnx_policy(checkpoint, obs_dim, action_low, action_high, seed)
    from policies.checkpoint import agent_from_checkpoint, make_agent, read_checkpoint
    path = None if checkpoint == 'none' else (Path(checkpoint) if checkpoint
                                              else shipped_model_path())
    if path is None:
        config = dataclasses.replace(default_config(algorithm), buffer_size=1)
        agent = make_agent(algorithm, obs_dim, action_low, action_high, config, seed)
        return agent, 0, f'untrained {algorithm} (fresh weights)'
    saved = read_checkpoint(path)
    agent = agent_from_checkpoint(saved, seed=seed, buffer_size=1)
    check_vehicle(agent, obs_dim, action_low, action_high)
    return agent, int(saved.get('metadata', {}).get('weights_version', 0)), str(path)


def load_onnx_policy(checkpoint: str, obs_dim: int, action_low, action_high, seed: int):
    from ua2mdc_ros.onnx_policy import OnnxPolicy
    if checkpoint == 'none':
        raise ValueError("the onnx backend flies exported weights: give checkpoint:=FILE.onnx "
                         "(fresh weights need backend:=torch)")
    path = Path(checkpoint) if checkpoint else shipped_model_path(DEFAULT_ONNX_MODEL_NAME)
    if path is None or not path.is_file():
        raise ValueError(f'no ONNX policy at {path or DEFAULT_ONNX_MODEL_NAME!r}; make one with '
                         '`ros2 run ua2mdc_ros export CHECKPOINT OUT.onnx`')
    policy = OnnxPolicy(path, seed=seed)
    check_vehicle(policy, obs_dim, action_low, action_high)
    return policy, policy.weights_version, f'{path} (onnx backend)'


def check_vehicle(agent, obs_dim: int, action_low, action_high) -> None:
    if agent.obs_dim != obs_dim or not np.allclose(agent.action_low, action_low) \
            or not np.allclose(agent.action_high, action_high):
        raise ValueError(
            f'policy is for {agent.obs_dim} observations and actions in '
            f'{agent.action_low}..{agent.action_high}; this vehicle declares {obs_dim} and '
            f'{list(action_low)}..{list(action_high)}')


class LatencyWindow:
    """The last `size` observation-to-command times inside the node, for the p50 / p99 that
    the diagnostics report (what the node itself adds to a vehicle's control loop)."""

    def __init__(self, size: int = 500):
        self.samples = collections.deque(maxlen=size)

    def record(self, seconds: float) -> None:
        self.samples.append(seconds)

    def summary(self) -> dict:
        if not self.samples:
            return {}
        ms = np.array(self.samples) * 1e3
        return {'in_node_ms_p50': float(np.percentile(ms, 50)),
                'in_node_ms_p99': float(np.percentile(ms, 99)),
                'in_node_samples': len(ms)}


class PolicyRuntime:
    def __init__(self, agent, weights_version: int, settings: DecisionSettings,
                 epistemic_warn_threshold: float):
        settings.validate()
        self.agent = agent
        self.weights_version = weights_version
        self.settings = settings
        self.epistemic_warn_threshold = epistemic_warn_threshold
        self.decisions = 0
        self.bad_inputs = 0
        self.weights_refused = 0
        self.last_error = ''
        self.last_diagnostics: Optional[DecisionDiagnostics] = None
        self.last_observation_time: Optional[float] = None

    def decide(self, observation, now: Optional[float] = None):
        """-> (command in vehicle units, diagnostics). Raises ValueError on a bad observation
        (and counts it); the agent is untouched."""
        try:
            obs = self.agent.check_obs(observation)
        except ValueError as error:
            self.record_bad_input(error)
            raise
        s = self.settings
        overrides = {}
        if self.agent.algorithm == 'ua2mdc':
            overrides = dict(alpha=s.alpha, ucb_lambda=s.lambda_in_force,
                             num_candidates=s.num_candidates)
        command, diagnostics = self.agent.act(obs, explore=s.explore, **overrides)
        self.decisions += 1
        self.last_diagnostics = diagnostics
        self.last_observation_time = time.monotonic() if now is None else now
        return command, diagnostics

    def record_bad_input(self, error: Exception) -> None:
        self.bad_inputs += 1
        self.last_error = str(error)

    def adopt(self, checkpoint_bytes: bytes) -> int:
        """Hot-swap to shipped weights after checking them; returns the new version.
        Raises ValueError (and keeps the current weights) when they do not fit."""
        try:
            return self._adopt(checkpoint_bytes)
        except ValueError:
            self.weights_refused += 1
            raise

    def _adopt(self, checkpoint_bytes: bytes) -> int:
        if not hasattr(self.agent, 'load_state_dict'):
            raise ValueError('the onnx backend flies the weights it was exported with; '
                             'export the new checkpoint, or run backend:=torch to take weights '
                             'from a trainer')
        from policies.checkpoint import agent_from_checkpoint, from_bytes
        saved = from_bytes(checkpoint_bytes)
        version = int(saved.get('metadata', {}).get('weights_version', -1))
        if version <= self.weights_version:
            raise ValueError(f'weights version {version} is not newer than '
                             f'{self.weights_version}')
        a = self.agent
        candidate = a
        if saved['algorithm'] != a.algorithm or saved['config'] != config_to_dict(a.config):
            # another structure: build it (a policy never trains, so a one-slot buffer)
            candidate = agent_from_checkpoint(saved, buffer_size=1)
            check_vehicle(candidate, a.obs_dim, a.action_low, a.action_high)
        else:
            check_vehicle(a, saved['obs_dim'], saved['action_low'], saved['action_high'])
            candidate.load_state_dict(saved['weights'], networks=('actor', 'critic'))
        self.agent = candidate
        self.weights_version = version
        return version

    def health(self, now: float, input_timeout: float) -> Tuple[str, str]:
        """-> (level 'OK' | 'WARN' | 'ERROR', message) for /diagnostics."""
        if self.last_observation_time is None:
            return 'ERROR', 'no observation received yet'
        silent = now - self.last_observation_time
        if silent > input_timeout:
            return 'ERROR', f'no observation for {silent:.1f} s: fallback command'
        d = self.last_diagnostics
        if d is not None and d.epistemic_std > self.epistemic_warn_threshold:
            return 'WARN', (f'epistemic spread {d.epistemic_std:.3g} above '
                            f'{self.epistemic_warn_threshold:.3g}')
        if self.last_error:
            return 'WARN', f'bad input ({self.bad_inputs} so far): {self.last_error}'
        return 'OK', 'deciding'
