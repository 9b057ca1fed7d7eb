# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The policy node's logic, ROS-free: decisions, run-time settings, weight hot-swap, health.

Torch is imported only by the torch backend's functions, so a policy node with the onnx
backend (ua2mdc_ros.runtime.onnx_policy) runs without PyTorch installed.
"""

import collections
import time
from typing import Optional, Tuple

import numpy as np
from policies.decisions import DecisionDiagnostics, lambda_in_force
from policies.limits import DEFAULT_MAX_VALUE_ABS, within_bounds
from policies.registry import decision_settings_of, RISK_SETTINGS
from policies.safety.alarm import AlarmCalibration, CrashAlarm
from policies.safety.shield import shielded_act
from ua2mdc_ros.runtime.policy_loading import (check_command_fits, checkpoint_decision_settings,
                                               DecisionSettings)
from ua2mdc_ros.runtime.policy_timing import VehicleWatch
from ua2mdc_ros.runtime.validation_flights import PolicyValidation
from ua2mdc_ros.runtime.weights_rule import (PreparedWeights, REFUSAL_REASONS,
                                             weights_message_bound, WeightsRefused)
from ua2mdc_ros.wire.interface import check_vehicle
from ua2mdc_ros.wire.weights_auth import SignedHeader, verify_body, verify_header, WeightsVersion

UNTRAINED_GRACE_S = 30.0   # a trainer's untrained shipments are expected this long (its warm-up)
# what `ros2 param set` may not change on a crowd (its rule, alpha and lambda are its file's)
CROWD_FIXED_SETTINGS = ('alpha', 'ucb_lambda', 'deploy_lambda', 'num_candidates', 'shield')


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
        self.settings_from_weights = set()   # decision settings new weights bring their own of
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
        self.vehicle = VehicleWatch()   # when it was last heard, and why it is quiet
        # a trainer's validation (the vehicle's start events say `validation`): deployed,
        # seeded decisions with the weights flying when it began, which are held till its end
        self.validation = PolicyValidation()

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

    def note_vehicle_event(self, event: dict, now: Optional[float] = None) -> Optional[str]:
        """
        Take a vehicle's 'hold', 'stop', 'start' or 'end' event (interface.EVENT_KINDS).

        -> a line worth logging (a validation begun or ended), or None.
        """
        now = time.monotonic() if now is None else now
        kind, said = event['event'], None
        self.vehicle.note_event(kind, now)
        if kind == 'stop':
            said = self.validation.end(self.agent)
        elif kind == 'start':
            if self.alarm is not None:
                self.alarm.reset()    # a new flight: the alarm's history starts afresh
                self.last_alarm = None
            said = self.validation.begin_episode(self.agent, event, self.weights_version) \
                if 'validation' in event else self.validation.end(self.agent)
        return said

    @property
    def validating(self) -> Optional[int]:
        """Return the id of the validation being flown, or None."""
        return self.validation.validation_id

    @property
    def explores(self) -> bool:
        """Whether decisions explore now: the mode asks it and no validation is being flown."""
        return self.settings.explore and self.validation.validation_id is None

    def input_state(self, now: float, input_timeout: float) -> str:
        """-> 'waiting', 'flying', 'held', 'stopped' or 'lost' (VehicleWatch.state)."""
        return self.vehicle.state(now, input_timeout)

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
        s, explore = self.settings, self.explores
        settings = decision_settings_of(self.agent)
        offered = {'alpha': s.alpha,
                   'ucb_lambda': lambda_in_force(explore, s.ucb_lambda, s.deploy_lambda),
                   'num_candidates': s.num_candidates,
                   # uniform random actions while exploring with untrained weights (until a
                   # trainer's first weights arrive), as in-process training does before
                   # learning starts; the policy's own one-slot buffer says nothing about that
                   'random_warmup': explore and self.untrained}
        overrides = {name: offered[name] for name in settings}
        # a validation flies the bare policy, as `train --validate-every` does: no shield
        shield = s.shield_rule() if set(RISK_SETTINGS) <= set(settings) and \
            self.validating is None else None
        if shield is None:
            command, diagnostics = self.agent.act(obs, explore=explore, **overrides)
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
        self.vehicle.observation_at = now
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
            from policies.files.checkpoint import agent_from_checkpoint, from_bytes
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
        trained = checkpoint_decision_settings(self.agent)
        for name in self.settings_from_weights:
            setattr(self.settings, name, getattr(trained, name))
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

    def status_values(self) -> dict:
        """Return the runtime's values of the policy's /diagnostics status."""
        values = {'weights_version': self.weights_version, 'decisions': self.decisions,
                  'bad_inputs': self.bad_inputs, 'weights_refused': self.weights_refused,
                  'shielded_decisions': self.shielded,
                  'shield': self.settings.shield_rule() is not None,
                  'bad_commands': self.bad_commands, 'follow_trainer': self.follow_trainer,
                  'trainer_run': self.trainer_run or 0, 'weights_updates': self.updates,
                  **{f'weights_refused_{reason}': self.refusals[reason]
                     for reason in REFUSAL_REASONS},
                  'mode': self.settings.mode, 'crash_alarm': self.alarm is not None,
                  'alarm_decisions': self.alarm_decisions, 'alarms_raised': self.alarms_raised,
                  **self.validation.status_values(),
                  **{f'decisions_by_{who}': count
                     for who, count in sorted(self.member_decisions.items())}}
        if self.last_alarm is not None:
            values['crash_risk'] = self.last_alarm[0]
        if self.last_diagnostics is not None:
            values.update(self.last_diagnostics._asdict())
        return values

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
            silent = now - self.vehicle.observation_at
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
