# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The policy node's logic, ROS-free: decisions, run-time settings, weight hot-swap, health.

Torch is imported only by the torch backend's functions, so a policy node with the onnx
backend (ua2mdc_ros.runtime.onnx_policy) runs without PyTorch installed.
"""

import collections
import dataclasses
from dataclasses import dataclass
from pathlib import Path
import time
from typing import NamedTuple, Optional, Tuple

import numpy as np
from policies.alarm import AlarmCalibration, calibration_from_metadata, CrashAlarm
from policies.config import UA2MDCConfig
from policies.decisions import check_decision_inputs, lambda_in_force
from policies.diagnostics import DecisionDiagnostics
from policies.limits import DEFAULT_MAX_VALUE_ABS, within_bounds
from policies.registry import decision_settings_of, default_config, RISK_SETTINGS
from policies.shield import Shield, shielded_act, THRESHOLD_KEY
from ua2mdc_ros.wire.interface import check_vehicle
from ua2mdc_ros.wire.weights_auth import SignedHeader, verify_body, verify_header, WeightsVersion

MODES = ('explore', 'deploy')
BACKENDS = ('torch', 'onnx')
DEFAULT_MODEL_NAME = 'ua2mdc_crowd.pt'         # the shipped decision: a crowd (policies/crowd.py)
DEFAULT_ONNX_MODEL_NAME = 'ua2mdc_crowd.onnx'  # the same crowd, exported (`export`)
UNTRAINED_GRACE_S = 30.0   # a trainer's untrained shipments are expected this long (its warm-up)
# what `ros2 param set` may not change on a crowd (its rule, alpha and lambda are its file's)
CROWD_FIXED_SETTINGS = ('alpha', 'ucb_lambda', 'deploy_lambda', 'num_candidates', 'shield')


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

    @property
    def lambda_in_force(self) -> float:
        return lambda_in_force(self.explore, self.ucb_lambda, self.deploy_lambda)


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
    updates: int = 0      # the gradient updates behind its weights (0: unknown or untrained)
    alarm: Optional[AlarmCalibration] = None   # its calibrated crash alarm (policies/alarm.py)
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
    from policies.checkpoint import agent_from_checkpoint, make_agent, read_checkpoint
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


class WatchdogClock:
    """
    Tell the input watchdog's ticks that come on time from those that come late.

    A late tick means this process itself was stalled (a long callback, no CPU): what the
    vehicle sent meanwhile may still wait in the node's queue, and an executor runs due timers
    before waiting messages, so judging the vehicle lost then would be judging it by the
    node's own stall. Such a tick is counted (late_ticks) and the verdict waits for the next.
    """

    def __init__(self, period: float):
        self.period = float(period)
        self.last_tick: Optional[float] = None
        self.late_ticks = 0

    def on_time(self, now: float) -> bool:
        """Record a tick at `now`; False when it came over two periods after the last one."""
        late = self.last_tick is not None and now - self.last_tick > 2 * self.period
        self.last_tick = now
        self.late_ticks += late
        return not late


class PreparedWeights(NamedTuple):
    """Weights verified, parsed and built, ready to fly (PolicyRuntime.install)."""

    agent: object
    version: WeightsVersion
    updates: int


class WeightsRefused(ValueError):
    """Weights a policy will not fly; `reason` names the rule (a /diagnostics counter)."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# why weights are refused: each counted on /diagnostics as weights_refused_<reason>
REFUSAL_REASONS = ('not_following', 'malformed', 'signature', 'untrained', 'other_run', 'older',
                   'replay', 'unfit')
# a genuine weights message holds the flying agent's networks: anything much larger is refused
# unread (its size is known before it is deserialised)
WEIGHTS_SIZE_MARGIN = 2
WEIGHTS_HEADER_ALLOWANCE = 1 << 20


def weights_message_bound(agent) -> int:
    """
    Return the most bytes a weights message for this agent may have.

    WEIGHTS_SIZE_MARGIN times its own networks as a trainer ships them, and an allowance for
    the signature and the message's framing. A crowd or an ONNX graph takes no weights (its
    refusal says why): the allowance alone.
    """
    if not hasattr(agent, 'load_state_dict') or getattr(agent, 'deploy_only', False):
        return WEIGHTS_HEADER_ALLOWANCE
    from policies.checkpoint import checkpoint_dict, POLICY_NETWORKS, to_bytes
    body = to_bytes(checkpoint_dict(agent, {}, POLICY_NETWORKS))
    return WEIGHTS_SIZE_MARGIN * len(body) + WEIGHTS_HEADER_ALLOWANCE


class PolicyRuntime:
    """
    Decisions with every safety check, and weights that only a key holder can change.

    A command that is not finite or not within the vehicle's bounds is never returned: the
    fallback is, and it is counted (bad_commands) and reported as ERROR for error_hold_s.
    Observations beyond max_observation_abs are refused before they reach a network.
    """

    def __init__(self, agent, weights_version: int, settings: DecisionSettings,
                 epistemic_warn_threshold: float, key: Optional[bytes] = None,
                 fallback_command=None,
                 max_observation_abs: float = DEFAULT_MAX_VALUE_ABS,
                 error_hold_s: float = 10.0, untrained: bool = False,
                 follow_trainer: bool = False, trainer_run: int = 0, updates: int = 0,
                 alarm: Optional[AlarmCalibration] = None):
        self.agent = agent
        self.check_settings(settings)
        # the crash alarm of these weights (None: not calibrated, so no risk and no alarm)
        self.alarm = CrashAlarm(alarm) if alarm is not None else None
        self.last_alarm: Optional[Tuple[float, bool]] = None   # (crash_risk, on) of the last
        self.alarm_decisions = 0      # decisions with the alarm on
        self.alarms_raised = 0        # times it came on
        self.untrained = untrained      # fresh weights: no trainer's weights yet
        self.weights_version = weights_version
        self.version = WeightsVersion(0, int(weights_version))
        # who may change the weights: the rule above check_header
        self.follow_trainer = bool(follow_trainer)
        self.trainer_run: Optional[int] = int(trainer_run) or None   # pinned run (None: first)
        self.updates = int(updates)     # the updates behind the weights flying now
        self.refusals = dict.fromkeys(REFUSAL_REASONS, 0)
        # a deployed policy takes no weights: no bound to compute (it serialises the networks)
        self.max_weights_bytes = weights_message_bound(agent) if follow_trainer else 0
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
        # a crowd's decisions by who flew them: 'mean' (its members' mean) or member i
        self.member_decisions = collections.Counter()
        self.shielded = 0             # decisions the uncertainty shield made
        self.bad_inputs = 0
        self.bad_commands = 0
        self.weights_refused = 0
        self.first_untrained_refusal: Optional[float] = None   # when the first 'untrained' came
        # (time, why, WeightsRefused.reason) of the weights refused last
        self.last_refusal: Optional[Tuple[float, str, str]] = None
        self.last_error = ''
        self.last_error_time: Optional[float] = None
        self.last_bad_command_time: Optional[float] = None
        self.last_diagnostics: Optional[DecisionDiagnostics] = None
        self.last_observation_time: Optional[float] = None
        # the vehicle's own word on why it is quiet (its episode events): held by pacing,
        # or finished; a quiet vehicle that said neither is lost
        self.vehicle_held_at: Optional[float] = None
        self.vehicle_stopped_at: Optional[float] = None

    def check_settings(self, settings: DecisionSettings) -> None:
        """Raise ValueError for settings these weights cannot fly (a crowd's are its file's)."""
        settings.validate()
        if not getattr(self.agent, 'deploy_only', False):
            return
        if settings.explore:
            raise ValueError(f'a {self.agent.algorithm} flies deployed only: mode explore is '
                             'for training a single policy')
        fixed = DecisionSettings()     # what a crowd starts with: its rule is in its file
        changed = [name for name in CROWD_FIXED_SETTINGS
                   if getattr(settings, name) != getattr(fixed, name)]
        if changed:
            raise ValueError(f"a {self.agent.algorithm}'s rule travels in its file (make_crowd): "
                             f"{', '.join(changed)} do not apply to it")

    def note_vehicle_event(self, kind: str, now: Optional[float] = None) -> None:
        """Take a vehicle's 'hold', 'stop' or 'start' event (interface.EVENT_KINDS)."""
        now = time.monotonic() if now is None else now
        if kind == 'hold':
            self.vehicle_held_at = now
        elif kind == 'stop':
            self.vehicle_stopped_at = now
        elif kind == 'start':
            self.vehicle_stopped_at = None
            if self.alarm is not None:
                self.alarm.reset()    # a new flight: the alarm's history starts afresh
                self.last_alarm = None

    def input_state(self, now: float, input_timeout: float) -> str:
        """
        -> 'waiting' (nothing heard yet), 'flying', 'held', 'stopped' or 'lost'.

        Held: a paced lock-step vehicle said it waits for the trainer, within the timeout;
        stopped: it said it has finished. Only a lost vehicle gets the fallback command.
        """
        last = self.last_observation_time
        if last is None:
            return 'waiting'
        if now - last <= input_timeout:
            return 'flying'
        if self.vehicle_stopped_at is not None and self.vehicle_stopped_at >= last:
            return 'stopped'
        held = self.vehicle_held_at
        if held is not None and held >= last and now - held <= input_timeout:
            return 'held'
        return 'lost'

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
        settings = decision_settings_of(self.agent)
        offered = {'alpha': s.alpha, 'ucb_lambda': s.lambda_in_force,
                   'num_candidates': s.num_candidates,
                   # uniform random actions while exploring with untrained weights (until a
                   # trainer's first weights arrive), as in-process training does before
                   # learning starts; the policy's own one-slot buffer says nothing about that
                   'random_warmup': s.explore and self.untrained}
        overrides = {name: offered[name] for name in settings}
        shield = s.shield_rule() if set(RISK_SETTINGS) <= set(settings) else None
        if shield is None:
            command, diagnostics = self.agent.act(obs, explore=s.explore, **overrides)
        else:
            command, diagnostics = shielded_act(self.agent, obs, shield, **overrides)
            self.shielded += int(diagnostics.shield > 0)
        command = np.asarray(command, dtype=np.float32)
        if not (within_bounds(command, self.low, self.high)
                and np.all(np.isfinite(diagnostics))):
            self.bad_commands += 1
            self.last_bad_command_time = now
            self.last_error = f'non-finite or out-of-bounds command {command.tolist()}: fallback'
            self.last_error_time = now
            command = self.fallback_command.copy()
        self.decisions += 1
        if self.agent.algorithm == 'crowd':
            who = int(diagnostics.member)
            self.member_decisions['mean' if who < 0 else f'member_{who}'] += 1
        self.last_diagnostics = diagnostics
        if self.alarm is not None:
            self.update_alarm(diagnostics)
        self.last_observation_time = now
        return command, diagnostics

    def update_alarm(self, diagnostics: DecisionDiagnostics) -> None:
        was_on = self.last_alarm is not None and self.last_alarm[1]
        self.last_alarm = self.alarm.update(diagnostics.cvar_mean, diagnostics.epistemic_std,
                                            diagnostics.aleatoric_spread)
        if self.last_alarm[1]:
            self.alarm_decisions += 1
            self.alarms_raised += int(not was_on)

    def record_bad_input(self, error: Exception, now: Optional[float] = None) -> None:
        self.bad_inputs += 1
        self.last_error = str(error)[:200]
        self.last_error_time = time.monotonic() if now is None else now

    # -- weights -----------------------------------------------------------------------------
    # The rule (docs/SECURITY.md): a policy takes weights only with follow_trainer; then only
    # weights signed with its key, of the trainer run it follows (trainer_run, or the first run
    # it adopts), trained (updates > 0), no older than the weights it flies (their updates),
    # and newer within the run (its counter): a replay of anything it has flown, or of a run
    # before its own checkpoint, is never adopted.
    def check_header(self, layout, payload: bytes) -> SignedHeader:
        """
        Check a weights message's signature and version against the rule (fast: header only).

        Runs as a message arrives, so a forged or stale message never takes a genuine one's
        place. Raises WeightsRefused (counted).
        """
        try:
            if not self.follow_trainer:
                raise WeightsRefused('not_following', 'this policy follows no trainer '
                                     '(follow_trainer false): it flies its checkpoint only')
            if self.key is None:
                raise WeightsRefused('not_following', 'no weights key: this policy takes no '
                                     'weights')
            try:
                header = verify_header(self.key, layout, payload)
            except ValueError as error:
                raise WeightsRefused('signature', str(error)) from None
            self.check_version(header.version, header.updates)
        except WeightsRefused as error:
            self.record_refusal(error)
            raise
        return header

    def check_version(self, version: WeightsVersion, updates: int) -> None:
        """Raise WeightsRefused unless weights of this version and updates may fly now."""
        if updates == 0:
            raise WeightsRefused('untrained', f'weights version {tuple(version)} are untrained '
                                 '(0 updates)')
        if self.trainer_run is not None and version.run != self.trainer_run:
            raise WeightsRefused('other_run', f'weights of trainer run {version.run}; this '
                                 f'policy follows run {self.trainer_run} (restart the policy, '
                                 'or set trainer_run, to follow another)')
        if updates < self.updates:
            raise WeightsRefused('older', f'weights from {updates} updates are not newer than '
                                 f'the {self.updates} behind the weights flying now')
        if self.trainer_run is not None and version <= self.version:
            raise WeightsRefused('replay', f'weights version {tuple(version)} is not newer than '
                                 f'{tuple(self.version)} (a replay, or an older shipment)')
        if updates == self.updates:
            # within a run the updates only grow: the same count as the flying weights' is
            # the same weights, or a recorded message of its checkpoint's count (issue 44.3)
            raise WeightsRefused('older', f'weights from {updates} updates are not newer than '
                                 f'the {self.updates} behind the weights flying now')

    def prepare_weights(self, header: SignedHeader, layout, payload: bytes) -> PreparedWeights:
        """
        Check the body against the signed digest, then parse and build the new agent.

        Touches nothing that decisions read, so it may run on another thread. Raises
        WeightsRefused (counted) for anything corrupted, malformed or unfit.
        """
        try:
            try:
                body = verify_body(header, layout, payload)
            except ValueError as error:
                raise WeightsRefused('signature', str(error)) from None
            if not hasattr(self.agent, 'load_state_dict'):
                raise WeightsRefused('unfit', 'the onnx backend flies the weights it was '
                                     'exported with; export the new checkpoint, or run '
                                     'backend:=torch to take weights from a trainer')
            if getattr(self.agent, 'deploy_only', False):
                raise WeightsRefused('unfit', f'a {self.agent.algorithm} flies its own '
                                     "members: a trainer's weights would replace them")
            from policies.checkpoint import agent_from_checkpoint, from_bytes
            try:
                # a new agent (a policy never trains: a one-slot buffer), never the flying one
                candidate = agent_from_checkpoint(from_bytes(body), buffer_size=1)
                check_vehicle(candidate, self.agent.obs_dim, self.agent.action_low,
                              self.agent.action_high)
            except ValueError as error:
                raise WeightsRefused('unfit', str(error)) from None
        except WeightsRefused as error:
            self.record_refusal(error)
            raise
        return PreparedWeights(candidate, header.version, header.updates)

    def refuse_unreadable(self, size: int, why: str) -> WeightsRefused:
        """Count a weights message that cannot be read (too large, not a message); -> why."""
        error = WeightsRefused('malformed', f'weights message of {size:,} bytes refused unread: '
                               f'{why}')
        self.record_refusal(error)
        return error

    def record_refusal(self, error: WeightsRefused) -> None:
        self.weights_refused += 1
        self.refusals[error.reason] += 1
        self.last_refusal = (time.monotonic(), str(error)[:200], error.reason)
        if error.reason == 'untrained' and self.first_untrained_refusal is None:
            self.first_untrained_refusal = self.last_refusal[0]

    def install(self, prepared: PreparedWeights) -> int:
        """Fly prepared weights, unless weights installed meanwhile make them stale."""
        try:
            self.check_version(prepared.version, prepared.updates)
        except WeightsRefused as error:
            self.record_refusal(error)
            raise
        self.agent = prepared.agent
        self.untrained = False
        self.version = prepared.version
        self.trainer_run = prepared.version.run     # pinned from now on
        self.updates = prepared.updates
        self.weights_version = prepared.version.counter
        # a calibration is of the weights it was fitted on: a trainer's new weights have none
        self.alarm, self.last_alarm = None, None
        return self.weights_version

    def adopt(self, layout, payload: bytes) -> int:
        """check_header, prepare_weights and install in one go; -> the new version's counter."""
        header = self.check_header(layout, payload)
        return self.install(self.prepare_weights(header, layout, payload))

    def health(self, now: float, input_timeout: float) -> Tuple[str, str]:
        """
        -> (level 'OK' | 'WARN' | 'ERROR', message) for /diagnostics.

        Errors age out after error_hold_s, so one bad message does not leave the node at WARN for
        good.
        """
        state = self.input_state(now, input_timeout)
        if state == 'waiting':
            return 'WARN', 'no observation received yet'
        if state == 'lost':
            silent = now - self.last_observation_time
            return 'ERROR', f'no observation for {silent:.1f} s: fallback command'
        if state == 'stopped':
            return 'OK', 'the vehicle has finished: standing by'
        if state == 'held':
            return 'OK', 'the vehicle is held for the trainer (paced): standing by'
        if self.last_bad_command_time is not None and \
                now - self.last_bad_command_time <= self.error_hold_s:
            return 'ERROR', f'{self.bad_commands} bad commands replaced by the fallback'
        if self.untrained and self.last_refusal is not None:
            if self.last_refusal[2] == 'untrained':
                # a trainer ships its first weights before its first update: expected at every
                # training start, until its first trained weights arrive; for long, the trainer
                # is not learning (its own status says why)
                waited = time.monotonic() - self.first_untrained_refusal
                if waited <= UNTRAINED_GRACE_S:
                    return 'OK', ("untrained weights, as the trainer's: waiting for its first "
                                  'trained weights')
                return 'WARN', (f'flying untrained weights: the trainer has shipped only '
                                f'untrained weights for {waited:.0f} s (see its status)')
            return 'ERROR', (f'flying untrained weights: {self.weights_refused} weight messages '
                             f'refused, the last because {self.last_refusal[1]}')
        if self.last_alarm is not None and self.last_alarm[1]:
            c = self.alarm.calibration
            return 'WARN', (f'crash alarm: risk {self.last_alarm[0]:.2f} of a crash within '
                            f'{c.horizon_s:g} s (alarm at {c.threshold:.2f})')
        d = self.last_diagnostics
        if d is not None and d.shield:
            return 'WARN', (f'uncertainty shield deciding ({self.shielded} decisions so far): '
                            f'epistemic spread above {self.settings.shield_threshold:.3g}')
        if self.settings.shield and self.settings.shield_threshold <= 0.0:
            return 'WARN', ('shield asked for but not calibrated (shield_threshold 0): off; '
                            'python -m ua2mdc_ros.tools.calibrate_shield CHECKPOINT calibrates it')
        if d is not None and d.epistemic_std > self.epistemic_warn_threshold:
            return 'WARN', (f'epistemic spread {d.epistemic_std:.3g} above '
                            f'{self.epistemic_warn_threshold:.3g}')
        if self.last_error_time is not None and now - self.last_error_time <= self.error_hold_s:
            return 'WARN', f'bad input ({self.bad_inputs} so far): {self.last_error}'
        if self.last_refusal is not None and now - self.last_refusal[0] <= self.error_hold_s:
            return 'WARN', (f'weights refused ({self.weights_refused} so far): '
                            f'{self.last_refusal[1]}')
        return 'OK', 'deciding'
