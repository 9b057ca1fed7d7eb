# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
policy_node: UCB-chosen commands for each observation, live uncertainty, weight hot-swap.

Subscribes: observation (vehicle namespace), /ua2mdc/weights. Publishes: command,
uncertainty (self-describing Float32MultiArray, in the vehicle namespace) and the same on
/ua2mdc/uncertainty with the vehicle named (an empty segment 'vehicle:<namespace>'),
/diagnostics.
alpha, ucb_lambda, deploy_lambda, num_candidates and mode change at run time (ros2 param set).
backend:=onnx runs an exported decision graph with onnxruntime and never imports torch.
"""

from concurrent.futures import ThreadPoolExecutor
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from policies.registry import ALGORITHMS
from policies.shield import Shield
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, UInt8MultiArray
from ua2mdc_ros.interface import (COMMAND_LABEL, decode_vector, encode_segments,
                                  encode_uncertainty, InterfaceError, OBSERVATION_LABEL)
from ua2mdc_ros.node_helpers import (CallbackGuard, CONTROL_QOS, diagnostic_array, LATCHED_QOS,
                                     run_node, TELEMETRY_QOS)
from ua2mdc_ros.parameters import declare_parameters, FromCheckpoint, Parameter
from ua2mdc_ros.policy_runtime import (BACKENDS, checkpoint_decision_settings, DecisionSettings,
                                       LatencyWindow, load_policy, MODES, PolicyRuntime)
from ua2mdc_ros.ros_messages import (bytes_from_uint8_multiarray, from_multiarray,
                                     to_float32_multiarray)
from ua2mdc_ros.weights_auth import load_or_create_key

PARAMETERS = (
    Parameter('checkpoint', '', 'checkpoint file; "" the shipped policy (fresh weights if none '
              'ships), `none` fresh weights; with `backend` onnx an exported `.onnx` ("" the '
              'shipped one)'),
    Parameter('backend', 'torch', '`torch` (a checkpoint; takes weights from a trainer) or '
              '`onnx` (an exported graph run by onnxruntime, never imports torch, flies fixed '
              'weights)', choices=BACKENDS),
    Parameter('algorithm', 'ua2mdc', 'algorithm for fresh weights', choices=ALGORITHMS),
    Parameter('observation_size', 8, 'observation values per message (a checkpoint must match)',
              1, 10_000),
    Parameter('action_low', [-1.0, -1.0], 'command lower bounds (a checkpoint must match)'),
    Parameter('action_high', [1.0, 1.0], 'command upper bounds (a checkpoint must match)'),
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
              '`shield_alpha` with `shield_lambda` (README: the uncertainty shield)',
              runtime=True),
    Parameter('shield_threshold', FromCheckpoint(float), 'epistemic spread above which the '
              "shield decides (the checkpoint's calibration, python -m ua2mdc_ros.shield; 0: "
              'not calibrated, the shield stays off)', 0.0, 1e9, runtime=True),
    Parameter('shield_alpha', Shield.alpha, "the shield's CVaR level (never above `alpha`)",
              0.001, 1.0, runtime=True),
    Parameter('shield_lambda', Shield.ucb_lambda, "the shield's lambda (negative: penalise "
              'critic disagreement)', -10.0, 10.0, runtime=True),
    Parameter('epistemic_warn_threshold', 50.0, 'diagnostics WARN above this epistemic spread',
              0.0, 1e9),
    Parameter('max_observation_abs', 1e4, 'an observation with a value beyond +- this is '
              'refused (counted)', 0.0, 1e30),
    Parameter('weights_key_file', '', 'the key weights must be signed with ("": '
              '$ROS_HOME/ua2mdc/weights.key, created on first use)'),
    Parameter('input_timeout_s', 1.0, 'no observation for this long: fallback command, '
              'diagnostics ERROR', 0.01, 3600.0),
    Parameter('fallback_command', [], 'published when input stops, and in place of any '
              'non-finite or out-of-bounds decision; [] the middle of the bounds; checked '
              "against the vehicle's size and bounds at start"),
    Parameter('seed', 0, 'seed of the parameter noise'),
)
SPEC = {p.name: p for p in PARAMETERS}
RUNTIME_PARAMETERS = tuple(p.name for p in PARAMETERS if p.runtime)
DECISION_SETTINGS = tuple(p.name for p in PARAMETERS if isinstance(p.default, FromCheckpoint))


class PolicyNode(Node):
    def __init__(self):
        super().__init__('policy_node', namespace='lander')
        p = declare_parameters(self, PARAMETERS,
                               names=[n for n in SPEC if n not in DECISION_SETTINGS])
        self.input_timeout = p.input_timeout_s
        if p.backend == 'torch':
            from policies.cpu import configure_cpu
            import torch
            configure_cpu(1)
            torch.manual_seed(p.seed)
        key, key_path, _ = load_or_create_key(p.weights_key_file or None)
        agent, version, source, untrained, calibrated = load_policy(
            p.checkpoint, p.algorithm, p.observation_size, p.action_low, p.action_high, p.seed,
            p.backend)
        # the decision settings default to the checkpoint's (what it was trained and is
        # evaluated with); -p or a parameter file overrides them, and so does ros2 param set
        trained = checkpoint_decision_settings(agent)
        decision = declare_parameters(self, PARAMETERS, names=DECISION_SETTINGS,
                                      defaults={**vars(trained), 'shield_threshold': calibrated})
        settings = DecisionSettings(**vars(decision), mode=p.mode, shield=p.shield,
                                    shield_alpha=p.shield_alpha, shield_lambda=p.shield_lambda)
        settings.validate()
        self.runtime = PolicyRuntime(agent, version, settings, p.epistemic_warn_threshold,
                                     key=key, fallback_command=p.fallback_command or None,
                                     max_observation_abs=p.max_observation_abs,
                                     untrained=untrained)
        self.fallback_message = to_float32_multiarray(
            *encode_segments([(COMMAND_LABEL, self.runtime.fallback_command)]))
        self.guard = CallbackGuard(self.get_logger())
        # weights are verified, parsed and built on a worker thread, off the decision path
        self.weights_worker = ThreadPoolExecutor(max_workers=1)
        self.weights_job = None
        self.weights_waiting = None
        self.weights_superseded = 0
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)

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
        self.create_subscription(Float32MultiArray, 'observation',
                                 guard('observation', self.on_observation), CONTROL_QOS)
        self.create_subscription(UInt8MultiArray, '/ua2mdc/weights',
                                 guard('weights', self.on_weights), LATCHED_QOS)
        self.create_timer(min(0.5, self.input_timeout / 2), guard('watchdog', self.on_watchdog))
        self.create_timer(0.02, guard('weights_install', self.install_ready_weights))
        self.create_timer(1.0, guard('diagnostics', self.publish_diagnostics))
        self.fallback_sent = False
        self.in_node_latency = LatencyWindow()
        self.get_logger().info(f'policy: {source}, weights version {version}, '
                               f'{agent.parameter_count():,} parameters, mode {settings.mode}; '
                               f'weights must be signed with {key_path}')

    # -- callbacks ---------------------------------------------------------------------------
    def on_observation(self, msg: Float32MultiArray) -> None:
        started = time.perf_counter()
        try:
            observation = decode_vector(*from_multiarray(msg), OBSERVATION_LABEL)
        except InterfaceError as error:
            self.runtime.record_bad_input(error)
            self.get_logger().warn(f'bad observation: {error}', throttle_duration_sec=2.0)
            return
        try:
            command, diagnostics = self.runtime.decide(observation)  # counts bad values itself
        except ValueError as error:
            self.get_logger().warn(f'bad observation: {error}', throttle_duration_sec=2.0)
            return
        self.fallback_sent = False
        self.command_pub.publish(to_float32_multiarray(
            *encode_segments([(COMMAND_LABEL, command)])))
        self.in_node_latency.record(time.perf_counter() - started)
        message = to_float32_multiarray(*encode_uncertainty(
            diagnostics, self.runtime.weights_version, self.runtime.settings.explore,
            self.vehicle))
        self.uncertainty_pub.publish(message)
        self.shared_uncertainty_pub.publish(message)

    def on_weights(self, msg: UInt8MultiArray) -> None:
        """Hand the message to the worker; while it is busy keep only the newest one."""
        message = bytes_from_uint8_multiarray(msg)
        if self.weights_job is None:
            self.weights_job = self.weights_worker.submit(self.runtime.prepare_weights, *message)
        else:
            if self.weights_waiting is not None:
                self.weights_superseded += 1   # a newer message came before it was looked at
            self.weights_waiting = message

    def install_ready_weights(self) -> None:
        job = self.weights_job
        if job is None or not job.done():
            return
        self.weights_job = None
        if self.weights_waiting is not None:
            self.weights_job = self.weights_worker.submit(self.runtime.prepare_weights,
                                                          *self.weights_waiting)
            self.weights_waiting = None
        try:
            version = self.runtime.install(job.result())
        except (InterfaceError, ValueError) as error:
            self.get_logger().warn(f'weights refused ({self.runtime.weights_refused} so far): '
                                   f'{error}', throttle_duration_sec=5.0)
            return
        self.get_logger().info(f'adopted weights version {version}', throttle_duration_sec=5.0)

    def on_watchdog(self) -> None:
        last = self.runtime.last_observation_time
        if last is not None and time.monotonic() - last > self.input_timeout \
                and not self.fallback_sent:
            self.command_pub.publish(self.fallback_message)
            self.fallback_sent = True
            self.get_logger().error(f'no observation for {self.input_timeout} s: '
                                    'fallback command published')
            self.publish_diagnostics()

    def on_set_parameters(self, parameters) -> SetParametersResult:
        """Validate run-time changes as a whole before any is applied."""
        trial = DecisionSettings(**vars(self.runtime.settings))
        try:
            for p in parameters:
                if p.name in RUNTIME_PARAMETERS:
                    setattr(trial, p.name, SPEC[p.name].check(p.value))
            trial.validate()
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def on_parameters_set(self, parameters) -> None:
        for p in parameters:
            if p.name in RUNTIME_PARAMETERS:
                setattr(self.runtime.settings, p.name, p.value)
                self.get_logger().info(f'{p.name} = {p.value}')

    def publish_diagnostics(self) -> None:
        level, message = self.runtime.health(time.monotonic(), self.input_timeout)
        level, message = self.guard.worst(level, message, time.monotonic())
        d = self.runtime.last_diagnostics
        values = {'weights_version': self.runtime.weights_version,
                  'decisions': self.runtime.decisions, 'bad_inputs': self.runtime.bad_inputs,
                  'weights_refused': self.runtime.weights_refused,
                  'shielded_decisions': self.runtime.shielded,
                  'shield': self.runtime.settings.shield_rule() is not None,
                  'weights_superseded': self.weights_superseded,
                  'bad_commands': self.runtime.bad_commands,
                  'callback_errors': self.guard.total,
                  'mode': self.runtime.settings.mode}
        values.update(self.in_node_latency.summary())
        if d is not None:
            values.update(d._asdict())
        self.diagnostics_pub.publish(
            diagnostic_array(self, [('ua2mdc: policy_node', level, message, values)]))


def main(args=None) -> int:
    return run_node(args, PolicyNode, on_exit=lambda node: node.weights_worker.shutdown(
        wait=False, cancel_futures=True))


if __name__ == '__main__':
    sys.exit(main())
