# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The policy node's logic, ROS-free: decisions, run-time settings, weight hot-swap, health.

Torch is imported only by the torch backend's functions, so a policy node with the onnx
backend (ua2mdc_ros.onnx_policy) runs without PyTorch installed.
"""

import collections
import dataclasses
from dataclasses import dataclass
import math
from pathlib import Path
import time
from typing import NamedTuple, Optional, Tuple

import numpy as np
from policies.config import default_config, UA2MDCConfig
from policies.diagnostics import DecisionDiagnostics
from policies.shield import Shield, shielded_act, THRESHOLD_KEY
from ua2mdc_ros.weights_auth import verify_weights, WeightsVersion

MODES = ('explore', 'deploy')
BACKENDS = ('torch', 'onnx')
DEFAULT_MODEL_NAME = 'ua2mdc_lander.pt'
DEFAULT_ONNX_MODEL_NAME = 'ua2mdc_lander.onnx'  # the same policy, exported (`export`)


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
    candidates.append(Path(__file__).resolve().parents[1] / 'models')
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
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f'alpha must lie in (0, 1], got {self.alpha}')
        if self.num_candidates < 1:
            raise ValueError(f'num_candidates must be >= 1, got {self.num_candidates}')
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        if not (math.isfinite(self.ucb_lambda) and math.isfinite(self.deploy_lambda)):
            raise ValueError('lambdas must be finite')
        Shield(self.shield_threshold, self.shield_alpha, self.shield_lambda)   # its checks

    def shield_rule(self) -> Optional[Shield]:
        """Return the shield in force (None: off, exploring, or no threshold)."""
        if not self.shield or self.explore or self.shield_threshold <= 0.0:
            return None
        return Shield(self.shield_threshold, self.shield_alpha, self.shield_lambda)

    @property
    def explore(self) -> bool:
        return self.mode == 'explore'

    @property
    def lambda_in_force(self) -> float:
        return self.ucb_lambda if self.explore else self.deploy_lambda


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
    shield_threshold: float = 0.0   # calibrated (policies/shield.py); 0: not calibrated


def load_policy(checkpoint: str, algorithm: str, obs_dim: int, action_low, action_high,
                seed: int, backend: str = 'torch') -> LoadedPolicy:
    """
    -> (agent, weights version, where it came from, untrained).

    '' means the shipped model when it exists, otherwise freshly initialised weights for
    `algorithm`; 'none' always means fresh weights (to train from scratch through ROS). backend
    'onnx': an exported .onnx file ('' the shipped one), run by onnxruntime without torch.
    """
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
        return LoadedPolicy(agent, 0, f'untrained {algorithm} (fresh weights)', True)
    saved = read_checkpoint(path)
    agent = agent_from_checkpoint(saved, seed=seed, buffer_size=1)
    check_vehicle(agent, obs_dim, action_low, action_high)
    metadata = saved.get('metadata', {})
    return LoadedPolicy(agent, int(metadata.get('weights_version', 0)), str(path), False,
                        float(metadata.get(THRESHOLD_KEY, 0.0)))


def load_onnx_policy(checkpoint: str, obs_dim: int, action_low, action_high, seed: int):
    from ua2mdc_ros.onnx_policy import OnnxPolicy
    if checkpoint == 'none':
        raise ValueError('the onnx backend flies exported weights: give checkpoint:=FILE.onnx '
                         '(fresh weights need backend:=torch)')
    path = Path(checkpoint) if checkpoint else shipped_model_path(DEFAULT_ONNX_MODEL_NAME)
    if path is None or not path.is_file():
        raise ValueError(f'no ONNX policy at {path or DEFAULT_ONNX_MODEL_NAME!r}; make one with '
                         '`ros2 run ua2mdc_ros export CHECKPOINT OUT.onnx`')
    policy = OnnxPolicy(path, seed=seed)
    check_vehicle(policy, obs_dim, action_low, action_high)
    return LoadedPolicy(policy, policy.weights_version, f'{path} (onnx backend)', False)


def check_command_fits(command, low, high, name: str) -> np.ndarray:
    """Return a command of the vehicle's size, finite and within its bounds, or ValueError."""
    array = np.asarray(command, dtype=np.float32).reshape(-1)
    if array.shape != np.shape(low) or not np.all(np.isfinite(array)) or \
            np.any(array < low) or np.any(array > high):
        raise ValueError(f'{name} {array.tolist()} does not fit the vehicle: '
                         f'{np.size(low)} values within {np.asarray(low).tolist()}..'
                         f'{np.asarray(high).tolist()}')
    return array


def check_vehicle(agent, obs_dim: int, action_low, action_high) -> None:
    if agent.obs_dim != obs_dim or not np.allclose(agent.action_low, action_low) \
            or not np.allclose(agent.action_high, action_high):
        raise ValueError(
            f'policy is for {agent.obs_dim} observations and actions in '
            f'{agent.action_low}..{agent.action_high}; this vehicle declares {obs_dim} and '
            f'{list(action_low)}..{list(action_high)}')


class LatencyWindow:
    """
    A window of decision latencies inside the node.

    The last `size` observation-to-command times inside the node, for the p50 / p99 that
    the diagnostics report (what the node itself adds to a vehicle's control loop).
    """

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


class PreparedWeights(NamedTuple):
    """Weights verified, parsed and built, ready to fly (PolicyRuntime.install)."""

    agent: object
    version: WeightsVersion


class PolicyRuntime:
    """
    Decisions with every safety check, and weights that only a key holder can change.

    A command that is not finite or not within the vehicle's bounds is never returned: the
    fallback is, and it is counted (bad_commands) and reported as ERROR for error_hold_s.
    Observations beyond max_observation_abs are refused before they reach a network.
    """

    def __init__(self, agent, weights_version: int, settings: DecisionSettings,
                 epistemic_warn_threshold: float, key: Optional[bytes] = None,
                 fallback_command=None, max_observation_abs: float = 1e4,
                 error_hold_s: float = 10.0, untrained: bool = False):
        settings.validate()
        self.agent = agent
        self.untrained = untrained      # fresh weights: no trainer's weights yet
        self.weights_version = weights_version
        self.version = WeightsVersion(0, int(weights_version))
        self.settings = settings
        self.epistemic_warn_threshold = epistemic_warn_threshold
        self.key = key
        self.low = np.asarray(agent.action_low, dtype=np.float32)
        self.high = np.asarray(agent.action_high, dtype=np.float32)
        fallback = (self.low + self.high) / 2 if fallback_command is None else fallback_command
        self.fallback_command = check_command_fits(fallback, self.low, self.high,
                                                   'fallback_command')
        self.max_observation_abs = float(max_observation_abs)
        self.error_hold_s = float(error_hold_s)
        self.decisions = 0
        self.shielded = 0             # decisions the uncertainty shield made
        self.bad_inputs = 0
        self.bad_commands = 0
        self.weights_refused = 0
        self.last_refusal: Optional[Tuple[float, str]] = None   # (time, why) of weights
        self.last_error = ''
        self.last_error_time: Optional[float] = None
        self.last_bad_command_time: Optional[float] = None
        self.last_diagnostics: Optional[DecisionDiagnostics] = None
        self.last_observation_time: Optional[float] = None

    def decide(self, observation, now: Optional[float] = None):
        """
        -> (command in vehicle units, diagnostics).

        Raises ValueError on a bad observation (and counts it); the agent is untouched.
        """
        now = time.monotonic() if now is None else now
        try:
            obs = self.agent.check_obs(observation)
            if np.any(np.abs(obs) > self.max_observation_abs):
                raise ValueError(f'observation beyond +-{self.max_observation_abs:g} '
                                 f'(max_observation_abs): {obs.tolist()}')
        except ValueError as error:
            self.record_bad_input(error, now)
            raise
        s = self.settings
        overrides = {}
        if self.agent.algorithm == 'ua2mdc':
            overrides = {'alpha': s.alpha, 'ucb_lambda': s.lambda_in_force,
                         'num_candidates': s.num_candidates}
        elif s.explore:
            # TD3 / DDPG: uniform random actions while the policy flies untrained weights
            # (until a trainer's first weights arrive), as in-process training does before
            # learning starts; the policy's own one-slot buffer says nothing about that
            overrides = {'random_warmup': self.untrained}
        shield = s.shield_rule() if self.agent.algorithm == 'ua2mdc' else None
        if shield is None:
            command, diagnostics = self.agent.act(obs, explore=s.explore, **overrides)
        else:
            command, diagnostics = shielded_act(self.agent, obs, shield, **overrides)
            self.shielded += int(diagnostics.shield > 0)
        command = np.asarray(command, dtype=np.float32)
        if not (np.all(np.isfinite(command)) and np.all(np.isfinite(diagnostics))
                and np.all(command >= self.low) and np.all(command <= self.high)):
            self.bad_commands += 1
            self.last_bad_command_time = now
            self.last_error = f'non-finite or out-of-bounds command {command.tolist()}: fallback'
            self.last_error_time = now
            command = self.fallback_command.copy()
        self.decisions += 1
        self.last_diagnostics = diagnostics
        self.last_observation_time = now
        return command, diagnostics

    def record_bad_input(self, error: Exception, now: Optional[float] = None) -> None:
        self.bad_inputs += 1
        self.last_error = str(error)[:200]
        self.last_error_time = time.monotonic() if now is None else now

    # -- weights -----------------------------------------------------------------------------
    def prepare_weights(self, layout, payload: bytes) -> PreparedWeights:
        """
        Verify the signature, then the version, then parse and build the new agent.

        Touches nothing that decisions read, so it may run on another thread. Raises ValueError
        (and counts it) for anything unsigned, wrongly signed, old, malformed or unfit.
        """
        try:
            if self.key is None:
                raise ValueError('no weights key: this policy takes no weights')
            version, body = verify_weights(self.key, layout, payload)
            if version <= self.version:
                raise ValueError(f'weights version {tuple(version)} is not newer than '
                                 f'{tuple(self.version)} (a replay, or an older run)')
            if not hasattr(self.agent, 'load_state_dict'):
                raise ValueError('the onnx backend flies the weights it was exported with; '
                                 'export the new checkpoint, or run backend:=torch to take '
                                 'weights from a trainer')
            from policies.checkpoint import agent_from_checkpoint, from_bytes
            saved = from_bytes(body)
            # a new agent (a policy never trains: a one-slot buffer), never the flying one
            candidate = agent_from_checkpoint(saved, buffer_size=1)
            check_vehicle(candidate, self.agent.obs_dim, self.agent.action_low,
                          self.agent.action_high)
        except ValueError as error:
            self.record_refusal(error)
            raise
        return PreparedWeights(candidate, version)

    def record_refusal(self, error: Exception) -> None:
        self.weights_refused += 1
        self.last_refusal = (time.monotonic(), str(error)[:200])

    def install(self, prepared: PreparedWeights) -> int:
        """Fly prepared weights (unless newer ones were installed meanwhile)."""
        if prepared.version <= self.version:
            error = ValueError(f'weights version {tuple(prepared.version)} is no longer newer')
            self.record_refusal(error)
            raise error
        self.agent = prepared.agent
        self.untrained = False
        self.version = prepared.version
        self.weights_version = prepared.version.counter
        return self.weights_version

    def adopt(self, layout, payload: bytes) -> int:
        """prepare_weights and install in one go; returns the new version's counter."""
        return self.install(self.prepare_weights(layout, payload))

    def health(self, now: float, input_timeout: float) -> Tuple[str, str]:
        """
        -> (level 'OK' | 'WARN' | 'ERROR', message) for /diagnostics.

        Errors age out after error_hold_s, so one bad message does not leave the node at WARN for
        good.
        """
        if self.last_observation_time is None:
            return 'ERROR', 'no observation received yet'
        silent = now - self.last_observation_time
        if silent > input_timeout:
            return 'ERROR', f'no observation for {silent:.1f} s: fallback command'
        if self.last_bad_command_time is not None and \
                now - self.last_bad_command_time <= self.error_hold_s:
            return 'ERROR', f'{self.bad_commands} bad commands replaced by the fallback'
        if self.untrained and self.last_refusal is not None:
            return 'ERROR', (f'flying untrained weights: {self.weights_refused} weight messages '
                             f'refused, the last because {self.last_refusal[1]}')
        d = self.last_diagnostics
        if d is not None and d.shield:
            return 'WARN', (f'uncertainty shield deciding ({self.shielded} decisions so far): '
                            f'epistemic spread above {self.settings.shield_threshold:.3g}')
        if self.settings.shield and self.settings.shield_threshold <= 0.0:
            return 'WARN', ('shield asked for but not calibrated (shield_threshold 0): off; '
                            'python -m ua2mdc_ros.shield CHECKPOINT calibrates it')
        if d is not None and d.epistemic_std > self.epistemic_warn_threshold:
            return 'WARN', (f'epistemic spread {d.epistemic_std:.3g} above '
                            f'{self.epistemic_warn_threshold:.3g}')
        if self.last_error_time is not None and now - self.last_error_time <= self.error_hold_s:
            return 'WARN', f'bad input ({self.bad_inputs} so far): {self.last_error}'
        if self.last_refusal is not None and now - self.last_refusal[0] <= self.error_hold_s:
            return 'WARN', (f'weights refused ({self.weights_refused} so far): '
                            f'{self.last_refusal[1]}')
        return 'OK', 'deciding'
