# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
policy_node: UCB-chosen commands for each observation, live uncertainty, weight hot-swap.

Subscribes: observation and episode (vehicle namespace; the vehicle's 'hold' and 'stop'
events tell a held or finished vehicle from a lost one), /ua2mdc/weights (only with
follow_trainer: which weights it takes, policy_runtime.PolicyRuntime.check_header). Publishes:
command,
uncertainty (self-describing Float32MultiArray, in the vehicle namespace) and the same on
/ua2mdc/uncertainty with the vehicle named (an empty segment 'vehicle:<namespace>'),
/diagnostics.
alpha, ucb_lambda, deploy_lambda, num_candidates and mode change at run time (ros2 param set).
backend:=onnx runs an exported decision graph with onnxruntime and never imports torch.
"""

import sys
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from policies.limits import DEFAULT_MAX_VALUE_ABS, MAX_OBS_DIM
from policies.registry import algorithm_names
from policies.safety.shield import Shield
from std_msgs.msg import Float32MultiArray, String, UInt8MultiArray
from ua2mdc_ros.nodes.weights_intake import WeightsIntake
from ua2mdc_ros.ros.endpoints import WatchedNode
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, CONTROL_QOS, diagnostic_array, EVENT_QOS,
                                         LogThrottle, MemoryGiveBack, read_message, run_node,
                                         take_waiting, TELEMETRY_QOS, WEIGHTS_READER_QOS)
from ua2mdc_ros.ros.parameters import declare_parameters, FromCheckpoint, Parameter, ParameterGuard
from ua2mdc_ros.ros.ros_messages import (from_multiarray, read_episode_event,
                                         to_float32_multiarray)
from ua2mdc_ros.runtime.policy_loading import (BACKENDS, checkpoint_decision_settings,
                                               DecisionSettings, flies_fresh_weights, load_policy,
                                               MODES)
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.runtime.policy_timing import LatencyWindow, WatchdogClock
from ua2mdc_ros.wire.interface import (check_vehicle, COMMAND_LABEL, decode_vector,
                                       encode_segments, encode_uncertainty, InterfaceError,
                                       OBSERVATION_LABEL)
from ua2mdc_ros.wire.weights_auth import load_or_create_key

PARAMETERS = (
    Parameter('checkpoint', '', 'checkpoint or crowd file; "" the shipped crowd (fresh weights '
              'if none ships), `ua2mdc_lander` the single shipped policy, `none` fresh '
              'weights; with `backend` onnx an exported `.onnx` ("" the shipped one)'),
    Parameter('backend', 'torch', '`torch` (a checkpoint; takes weights from a trainer) or '
              '`onnx` (an exported graph run by onnxruntime, never imports torch, flies fixed '
              'weights)', choices=BACKENDS),
    Parameter('algorithm', 'ua2mdc', 'algorithm for fresh weights', choices=algorithm_names),
    Parameter('observation_size', FromCheckpoint(int, fresh=8), 'observation values per message '
              '(set: checked against the checkpoint)', 1, MAX_OBS_DIM),
    Parameter('action_low', FromCheckpoint(list, fresh=[-1.0, -1.0]), 'command lower bounds '
              '(set: checked against the checkpoint)'),
    Parameter('action_high', FromCheckpoint(list, fresh=[1.0, 1.0]), 'command upper bounds '
              '(set: checked against the checkpoint)'),
    Parameter('mode', 'deploy', '`explore` (training: noisy candidates, `ucb_lambda`) or '
              '`deploy` (noise-free action among the candidates, `deploy_lambda`)',
              choices=MODES, runtime=True),
    Parameter('alpha', FromCheckpoint(float), 'CVaR level of the decisions', 0.001, 1.0,
              runtime=True),
    Parameter('ucb_lambda', FromCheckpoint(float), 'UCB lambda while exploring', -10.0, 10.0,
              runtime=True),
    Parameter('deploy_lambda', FromCheckpoint(float), 'lambda when deployed; negative '
              'penalises critic disagreement (pessimistic)', -10.0, 10.0, runtime=True),
    Parameter('num_candidates', FromCheckpoint(int), 'candidate actions per decision', 1, 256,
              runtime=True),
    Parameter('shield', False, 'deployed decisions go through the uncertainty shield: where the '
              "chosen action's epistemic spread exceeds `shield_threshold`, decide again at "
              '`shield_alpha` with `shield_lambda` (docs/ALGORITHM.md: the uncertainty shield)',
              runtime=True),
    Parameter('shield_threshold', FromCheckpoint(float), 'epistemic spread above which the '
              "shield decides (the checkpoint's calibration: calibrate_shield; 0: not "
              'calibrated, the shield stays off)', 0.0, 1e9, runtime=True),
    Parameter('shield_alpha', Shield.alpha, "the shield's CVaR level (never above `alpha`)",
              0.001, 1.0, runtime=True),
    Parameter('shield_lambda', Shield.ucb_lambda, "the shield's lambda (negative: penalise "
              'critic disagreement)', -10.0, 10.0, runtime=True),
    Parameter('epistemic_warn_threshold', 50.0, 'diagnostics WARN above this epistemic spread',
              0.0, 1e9),
    Parameter('max_observation_abs', DEFAULT_MAX_VALUE_ABS, 'an observation with a value '
              'beyond +- this is refused (counted)', 0.0, 1e30),
    Parameter('follow_trainer', False, 'take weights from a trainer (training through ROS); '
              'false: fly the checkpoint and nothing else (a deployed vehicle)'),
    Parameter('weights_topic', '/ua2mdc/weights', 'with `follow_trainer`: where its trainer '
              "ships weights (an absolute name: its trainer's `weights_topic`)", absolute=True),
    Parameter('trainer_run', 0, 'with `follow_trainer`: the trainer run to follow (its first '
              'start, ns since the epoch, as the trainer logs it); 0: the first run adopted. '
              'Never: weights of another run, untrained, older than those flying, or a replay',
              0, 2**63 - 1),
    Parameter('weights_key_file', '', 'the key weights must be signed with ("": '
              '$ROS_HOME/ua2mdc/weights.key, created on first use; a named file must exist)'),
    Parameter('input_timeout_s', 1.0, 'no observation for this long: fallback command, '
              'diagnostics ERROR', 0.01, 3600.0),
    Parameter('fallback_command', [], 'published when input stops, and in place of any '
              'non-finite or out-of-bounds decision; [] the middle of the bounds; checked '
              "against the vehicle's size and bounds at start"),
    Parameter('seed', 0, 'seed of the parameter noise'),
)
SPEC = {p.name: p for p in PARAMETERS}
# an observation message is its float32 values and ~50 bytes of layout: one over this much more
# is refused unread (five 1M-value observations cost 15-19 MB never given back, issue 44.8)
OBSERVATION_FRAMING_BYTES = 4096
EVENTS_DRAIN = 16   # episode events read before an observation (a flood delays it little)
VEHICLE_SIZES = ('observation_size', 'action_low', 'action_high')
DECISION_SETTINGS = tuple(p.name for p in PARAMETERS if isinstance(p.default, FromCheckpoint)
                          and p.name not in VEHICLE_SIZES)


def crowd_line(config: dict) -> str:
    """Return what a crowd (policies/safety/crowd.py) decides by, for the log."""
    rule, judges = config['rule'], config.get('num_critics', 0)
    judged = f"{judges} {'UA2-MDC' if config.get('judge_kind') == 'cvar' else 'TD3'} critics " \
        f"judge (alpha {rule['alpha']:g}, lambda {rule['ucb_lambda']:g})" if judges else \
        'no judges'
    gate = f", gate {rule['gate']:g}, margin {rule['margin']:g}" if rule['name'] == 'gated' \
        else ''
    return (f"crowd: {config.get('num_members', '?')} members, rule {rule['name']}{gate}; "
            f"{judged}; deployed only, its settings are its file's")


class PolicyNode(WatchedNode):
    def __init__(self, **node_options):
        # node_options: rclpy.node.Node's, for a policy built in another tool's process
        # (choose_policy --vehicle); from `ros2 run`, none
        super().__init__('policy_node', **{'namespace': 'lander', **node_options})
        p = declare_parameters(self, PARAMETERS, names=[
            n for n in SPEC if n not in DECISION_SETTINGS + VEHICLE_SIZES])
        self.input_timeout = p.input_timeout_s
        if p.backend == 'torch':
            from policies.cpu import configure_cpu
            import torch
            configure_cpu(1)
            torch.manual_seed(p.seed)
        key, key_path, _ = load_or_create_key(p.weights_key_file or None)
        loaded = self.load_weights(p)
        self.runtime = self.make_runtime(p, loaded, key)
        self.fallback_message = to_float32_multiarray(
            *encode_segments([(COMMAND_LABEL, self.runtime.fallback_command)]))
        self.guard = CallbackGuard(self.get_logger())
        self.memory = MemoryGiveBack()
        self.throttle = LogThrottle()
        self.weights = WeightsIntake(self.runtime, self.get_logger(), self.throttle,
                                     self.memory.note_refused)
        self.weights_sub = None   # a deployed policy does not even listen for weights
        self.parameter_guard = ParameterGuard(self, PARAMETERS, check=self.check_settings,
                                              apply=self.apply_setting)
        self.fallback_sent = False
        self.stop_noted = False
        self.in_node_latency = LatencyWindow()
        self.create_interfaces(p.weights_topic if p.follow_trainer else None,
                               loaded.agent.obs_dim)
        self.say_what_flies(p, loaded, key_path)

    def load_weights(self, p):
        """Load what the node flies; the vehicle's sizes default to it, and are checked."""
        if flies_fresh_weights(p.checkpoint, p.backend):
            sizes = declare_parameters(self, PARAMETERS, names=VEHICLE_SIZES, defaults={
                n: SPEC[n].default.fresh for n in VEHICLE_SIZES})
            return load_policy(p.checkpoint, p.algorithm, sizes.observation_size,
                               sizes.action_low, sizes.action_high, p.seed, p.backend)
        loaded = load_policy(p.checkpoint, p.algorithm, None, None, None, p.seed, p.backend)
        sizes = declare_parameters(self, PARAMETERS, names=VEHICLE_SIZES, defaults={
            'observation_size': loaded.agent.obs_dim,
            'action_low': list(loaded.agent.action_low),
            'action_high': list(loaded.agent.action_high)})
        check_vehicle(loaded.agent, sizes.observation_size, sizes.action_low,
                      sizes.action_high, whose='the parameters observation_size, action_low '
                      'and action_high say')
        return loaded

    def make_runtime(self, p, loaded, key) -> PolicyRuntime:
        """Return the runtime that flies the weights, with its decision settings declared."""
        # the decision settings default to the checkpoint's (what it was trained and is
        # evaluated with); -p or a parameter file overrides them, and so does ros2 param set
        trained = checkpoint_decision_settings(loaded.agent)
        decision = declare_parameters(self, PARAMETERS, names=DECISION_SETTINGS, defaults={
            **vars(trained), 'shield_threshold': loaded.shield_threshold})
        settings = DecisionSettings(**vars(decision), mode=p.mode, shield=p.shield,
                                    shield_alpha=p.shield_alpha, shield_lambda=p.shield_lambda)
        # following a trainer, those not set follow its weights' (a run's cvar_alpha: 0.1)
        runtime_settings = [n for n in ('alpha', 'ucb_lambda', 'deploy_lambda', 'num_candidates')
                            if getattr(decision, n) == getattr(trained, n)]
        # a checkpoint a trainer wrote names its run: follow that run, unless told another
        runtime = PolicyRuntime(
            loaded.agent, loaded.version, settings, p.epistemic_warn_threshold, key=key,
            fallback_command=p.fallback_command or None, max_observation_abs=p.max_observation_abs,
            untrained=loaded.untrained, follow_trainer=p.follow_trainer,
            trainer_run=p.trainer_run or loaded.trainer_run, updates=loaded.updates,
            alarm=loaded.alarm)
        runtime.settings_from_weights = set(runtime_settings if p.follow_trainer else ())
        return runtime

    def create_interfaces(self, weights_topic: Optional[str], obs_dim: int) -> None:
        """Create the publishers, the raw subscriptions (weights_topic: None, none) and timers."""
        self.command_pub = self.create_publisher(Float32MultiArray, 'command', CONTROL_QOS)
        # per vehicle, and on the shared topic that operators watch, naming the vehicle
        self.uncertainty_pub = self.create_publisher(Float32MultiArray, 'uncertainty',
                                                     TELEMETRY_QOS)
        self.shared_uncertainty_pub = self.create_publisher(
            Float32MultiArray, '/ua2mdc/uncertainty', TELEMETRY_QOS)
        self.vehicle = self.get_namespace()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        guard = self.guard
        # raw: what is not a message, or far larger than an observation, is a counted refusal
        self.max_observation_bytes = OBSERVATION_FRAMING_BYTES + 4 * obs_dim
        # the episode events first: an executor serves ready subscriptions in creation order
        self.episode_sub = self.create_subscription(
            String, 'episode', guard('episode', self.on_episode), EVENT_QOS, raw=True)
        self.create_subscription(Float32MultiArray, 'observation',
                                 guard('observation', self.on_observation), CONTROL_QOS,
                                 raw=True)
        if weights_topic is not None:
            self.weights_sub = self.create_subscription(
                UInt8MultiArray, weights_topic, guard('weights', self.on_weights),
                WEIGHTS_READER_QOS, raw=True)
            self.create_timer(0.02, guard('weights_install', self.weights.install_ready))
        self.watchdog_clock = WatchdogClock(min(0.5, self.input_timeout / 2))
        self.create_timer(self.watchdog_clock.period, guard('watchdog', self.on_watchdog))
        self.create_timer(1.0, guard('diagnostics', self.publish_diagnostics))

    def say_what_flies(self, p, loaded, key_path) -> None:
        """Log the weights, who may change them, the crowd's rule and the crash alarm."""
        agent, source, version, alarm = loaded.agent, loaded.source, loaded.version, loaded.alarm
        trainer_run, settings = self.runtime.trainer_run, self.runtime.settings
        follows = (f'follows trainer run {trainer_run}' if trainer_run else
                   'follows the first trainer run it adopts') if p.follow_trainer else \
            'flies this checkpoint only (follow_trainer false)'
        self.get_logger().info(f'policy: {source}, weights version {version}, '
                               f'{agent.parameter_count():,} parameters, mode {settings.mode}; '
                               f'{follows}; weights must be signed with {key_path}')
        if agent.algorithm == 'crowd':
            self.get_logger().info(crowd_line(agent.config))
        if alarm is None:
            self.get_logger().info('crash alarm: none (these weights have no calibration; '
                                   'scripts/fit_alarm.py fits one): /ua2mdc/uncertainty '
                                   'carries no crash_risk or alarm')
        else:
            self.get_logger().info(
                f'crash alarm: risk of a crash within {alarm.horizon_s:g} s, alarm at '
                f'{alarm.threshold:.3g} ({alarm.false_alarm_rate:.0%} of crash-free '
                f'calibration time); fitted on {alarm.fitted_on}')

    # -- callbacks ---------------------------------------------------------------------------
    def on_observation(self, data: bytes) -> None:
        started = time.perf_counter()
        # what the vehicle said before this observation (a validation episode's start) first
        for event in take_waiting(self.episode_sub, EVENTS_DRAIN):
            self.on_episode(event)
        try:
            msg = read_message(data, Float32MultiArray, self.max_observation_bytes)
            observation = decode_vector(*from_multiarray(msg), OBSERVATION_LABEL)
        except InterfaceError as error:
            self.memory.note_refused(len(data))
            self.runtime.record_bad_input(error)
            if self.throttle.due('bad observation', 2.0):
                self.get_logger().warn(f'bad observation: {error}')
            return
        try:
            command, diagnostics = self.runtime.decide(observation)  # counts bad values itself
        except ValueError as error:
            if self.throttle.due('bad observation', 2.0):
                self.get_logger().warn(f'bad observation: {error}')
            return
        self.fallback_sent = False
        # the decision's uncertainty goes out before its command: the vehicle's answer to the
        # command (its next transition, the episode's end) always comes after it, so a
        # recording that ends at a landing's end event holds the uncertainty of every command
        message = to_float32_multiarray(*encode_uncertainty(
            diagnostics, self.runtime.weights_version, self.runtime.explores,
            self.vehicle, self.runtime.last_alarm))
        self.uncertainty_pub.publish(message)
        self.shared_uncertainty_pub.publish(message)
        self.command_pub.publish(to_float32_multiarray(
            *encode_segments([(COMMAND_LABEL, command)])))
        self.in_node_latency.record(time.perf_counter() - started)

    def on_weights(self, data: bytes) -> None:
        """Take this weights message and every one queued behind it (take_waiting)."""
        self.weights.take(data)
        self.weights.take_queued(self.weights_sub)

    def on_episode(self, data: bytes) -> None:
        """Take a vehicle's events: 'hold' and 'stop' say why it is quiet (no fallback then)."""
        try:
            event = read_episode_event(data)
        except InterfaceError as error:
            self.runtime.record_bad_input(error)
            if self.throttle.due('bad episode event', 5.0):
                self.get_logger().warn(f'bad episode event: {error}')
            return
        asked = event.get('weights_version', self.runtime.weights_version)
        if event['event'] == 'start' and self.weights_sub is not None and \
                asked != self.runtime.weights_version:
            self.weights.take_under_test(self.weights_sub, asked)   # before it begins
        said = self.runtime.note_vehicle_event(event)
        if said is not None:
            self.get_logger().info(said)
        if event['event'] == 'start':
            self.stop_noted = False

    def on_watchdog(self) -> None:
        now = time.monotonic()
        if not self.watchdog_clock.on_time(now):
            return   # this node was stalled: read what waits in its queue before judging
        state = self.runtime.input_state(now, self.input_timeout)
        if state == 'lost' and not self.fallback_sent:
            self.command_pub.publish(self.fallback_message)
            self.fallback_sent = True
            self.get_logger().error(f'no observation for {self.input_timeout} s: '
                                    'fallback command published')
            self.publish_diagnostics()
        elif state == 'stopped' and not self.stop_noted:
            self.stop_noted = True
            self.get_logger().info('the vehicle has finished: standing by')

    def check_settings(self, parameters) -> None:
        """Validate run-time changes as a whole before any is applied (ValueError)."""
        trial = DecisionSettings(**vars(self.runtime.settings))
        for p in parameters:
            setattr(trial, p.name, SPEC[p.name].check(p.value))
        self.runtime.check_settings(trial)

    def apply_setting(self, name: str, value) -> None:
        setattr(self.runtime.settings, name, value)
        self.runtime.settings_from_weights.discard(name)   # the operator's from now on

    def publish_diagnostics(self) -> None:
        self.memory.due()
        level, message = self.runtime.health(time.monotonic(), self.input_timeout)
        level, message = self.guard.worst(level, message, time.monotonic())
        values = {**self.runtime.status_values(),
                  'weights_superseded': self.weights.superseded,
                  'callback_errors': self.guard.total,
                  'parameter_changes_refused': self.parameter_guard.refused,
                  'watchdog_late_ticks': self.watchdog_clock.late_ticks,
                  **self.in_node_latency.summary()}
        self.diagnostics_pub.publish(
            diagnostic_array(self, [('ua2mdc: policy_node', level, message, values)]))


def main(args=None) -> int:
    return run_node(args, PolicyNode, on_exit=lambda node: node.weights.shutdown(),
                    events_executor=True)


if __name__ == '__main__':
    sys.exit(main())
