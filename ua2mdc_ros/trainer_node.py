# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
trainer_node: learns from the transitions of one or several vehicles, ships weights.

Subscribes: <vehicle>/transition and <vehicle>/episode for each vehicle namespace (and
<vehicle>/uncertainty when tensorboard_dir is set: the decisions' mean CVaR and epistemic
spread per episode go to TensorBoard with the episode's return, outcome rates and losses).
Publishes: /ua2mdc/weights (UInt8MultiArray, reliable + transient-local, signed with the
weights key: ua2mdc_ros.weights_auth), /ua2mdc/training (Float32MultiArray of training
statistics, overall and per vehicle), /diagnostics (one status for the learner, one per
vehicle), and <vehicle>/learned (UInt64: that vehicle's transitions this process is done with,
for a vehicle that paces itself).
Updates run on a learner thread of their own, so every transition is stored as it arrives
(ua2mdc_ros.trainer_runtime). Checkpoints go to checkpoint_dir atomically; on restart the run
resumes from resume.pt there.
"""

from pathlib import Path
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from policies.checkpoint import (agent_from_checkpoint, make_agent, read_checkpoint,
                                 remove_stale_temp_files)
from policies.cpu import configure_cpu, flush_denormals
from policies.limits import DEFAULT_MAX_VALUE_ABS, MAX_OBS_DIM
from policies.registry import ALGORITHMS, default_config
from policies.seeding import seed_everything
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float32MultiArray, String, UInt64, UInt8MultiArray
from ua2mdc_ros.interface import (check_vehicle, decode_segments, encode_segments,
                                  InterfaceError, MAX_EVENT_CHARS, parse_episode_event,
                                  UNCERTAINTY_LABELS)
from ua2mdc_ros.node_helpers import (CallbackGuard, CONTROL_QOS, diagnostic_array, EVENT_QOS,
                                     LATCHED_QOS, run_node, telemetry_float, TELEMETRY_QOS,
                                     TRANSITION_QOS)
from ua2mdc_ros.parameters import declare_parameters, Parameter, ParameterGuard
from ua2mdc_ros.ros_messages import from_multiarray, to_float32_multiarray, to_uint8_multiarray
from ua2mdc_ros.trainer_runtime import TrainerRuntime
from ua2mdc_ros.training_log import DecisionMeans, OutcomeWindow, TensorBoardLog
from ua2mdc_ros.vehicle_intake import VehicleRefused
from ua2mdc_ros.weights_auth import load_or_create_key

# Paced vehicles hear what was learned when it changes: the learner wakes the ROS thread (a
# guard condition) after the work that changed it, so the ROS thread wakes once per update at
# most. Each wake-up takes the GIL from the learner (a py-spy profile: the ROS thread held it
# in 59 % of the GIL samples with a 100 Hz polling timer), so nothing polls fast; a slow timer
# notices a vehicle's writer matching (the first report) and repeats the count each second.
PROGRESS_CHECK_S = 0.1


PARAMETERS = (
    Parameter('algorithm', 'ua2mdc', 'ua2mdc, td3 or ddpg (Table II defaults)',
              choices=ALGORITHMS),
    Parameter('vehicle_namespaces', ['/lander'], 'one or several vehicles to learn from '
              '(absolute names)'),
    Parameter('observation_size', 8, 'the observation size every vehicle must have (checked '
              'per vehicle, and against `resume.pt` at start)', 1, MAX_OBS_DIM),
    Parameter('action_low', [-1.0, -1.0], 'command lower bounds every vehicle must have'),
    Parameter('action_high', [1.0, 1.0], 'command upper bounds every vehicle must have'),
    Parameter('max_updates_owed', 10_000.0, 'owed updates beyond this are forgone and counted '
              '(`updates_forgone`, diagnostics WARN): vehicles faster than the learner should '
              'be paced', 1.0, 1e12),
    Parameter('updates_per_transition', 1.0, 'gradient updates owed per stored transition',
              0.0, 64.0),
    Parameter('publish_every_updates', 250, 'ship weights after this many updates', 1,
              10_000_000),
    Parameter('checkpoint_every_updates', 5000, 'write `latest.pt` and `resume.pt` this often '
              '(and at shutdown)', 1, 100_000_000),
    Parameter('checkpoint_every_s', 300.0, 'and at least this often (seconds) while learning',
              1.0, 1e6),
    Parameter('overwrite_checkpoints', False, "let a fresh start overwrite a trained run's "
              'files in `checkpoint_dir` (refused otherwise)'),
    Parameter('checkpoint_dir', 'trainer_checkpoints', 'folder for `latest.pt` and `resume.pt` '
              '(`none` or "": none)'),
    Parameter('resume', True, 'continue from `checkpoint_dir/resume.pt` when present'),
    Parameter('buffer_size', 1_000_000, 'replay memory T', 1, 100_000_000),
    Parameter('initial_checkpoint', '', 'start from these weights (and their algorithm) when '
              'not resuming'),
    Parameter('max_observation_abs', DEFAULT_MAX_VALUE_ABS, 'transitions with an observation '
              'value beyond +- this are refused (counted)', 0.0, 1e30),
    Parameter('max_reward_abs', DEFAULT_MAX_VALUE_ABS, 'transitions with a reward beyond +- '
              'this are refused (counted)', 0.0, 1e30),
    Parameter('max_message_bytes', 65536, 'transition messages larger than this are refused '
              'before they are deserialised (counted)', 256, 1 << 30),
    Parameter('weights_key_file', '', 'the key that signs the weights ("": '
              '$ROS_HOME/ua2mdc/weights.key, created on first use)'),
    Parameter('tensorboard_dir', '', 'log per-episode scalars to TensorBoard here ("": off)'),
    Parameter('seed', 0, 'seed of initialisation, masks and sampling'),
)


class TrainerNode(Node):
    def __init__(self):
        super().__init__('trainer_node')
        p = declare_parameters(self, PARAMETERS)
        self.parameter_guard = ParameterGuard(self, PARAMETERS)
        vehicles = p.vehicle_namespaces
        self.publish_every = p.publish_every_updates
        self.checkpoint_every = p.checkpoint_every_updates
        self.max_message_bytes = p.max_message_bytes
        self.vehicles = [ns.rstrip('/') or '/' for ns in vehicles]
        if not vehicles or any(not ns.startswith('/') for ns in vehicles):
            raise ValueError(f'vehicle_namespaces must be absolute names such as /lander, '
                             f'got {vehicles}')

        self.key, key_path, created = load_or_create_key(p.weights_key_file or None)
        self.get_logger().info(f"{'created' if created else 'using'} weights key {key_path}")
        configure_cpu(1)
        folder = Path(p.checkpoint_dir) if p.checkpoint_dir not in ('', 'none') else None
        if folder is not None and folder.is_dir():
            stale = remove_stale_temp_files(folder)
            if stale:
                self.get_logger().info(f'removed {stale} temporary files of an interrupted '
                                       f'save in {folder}')
        options = {'vehicles': self.vehicles, 'max_updates_owed': p.max_updates_owed,
                   'max_observation_abs': p.max_observation_abs,
                   'max_reward_abs': p.max_reward_abs}
        self.runtime = TrainerRuntime.resume(
            folder, p.updates_per_transition, p.seed, self.get_logger().warn,
            vehicle_sizes=(p.observation_size, p.action_low, p.action_high), **options) \
            if (p.resume and folder) else None
        resumed = self.runtime is not None
        if self.runtime is None:
            TrainerRuntime.check_fresh_start(folder, p.overwrite_checkpoints)
            seed_everything(p.seed)
            if p.initial_checkpoint:
                agent = agent_from_checkpoint(read_checkpoint(p.initial_checkpoint), p.seed,
                                              p.buffer_size)
                check_vehicle(agent, p.observation_size, p.action_low, p.action_high)
                origin = f'{agent.algorithm} from {p.initial_checkpoint}'
            else:
                config = default_config(p.algorithm, buffer_size=p.buffer_size)
                agent = make_agent(p.algorithm, p.observation_size, p.action_low,
                                   p.action_high, config, p.seed)
                origin = f'a fresh {p.algorithm}'
            self.runtime = TrainerRuntime(agent, p.updates_per_transition, folder, **options)
            self.get_logger().info(f'training {origin} ({agent.parameter_count():,} parameters), '
                                   f'trainer run {self.runtime.run}')
        else:
            self.get_logger().info(f'resumed from {folder}: {self.runtime.agent.num_updates} '
                                   f'updates, {len(self.runtime.agent.buffer)} transitions, '
                                   f'trainer run {self.runtime.run}')
        started = time.monotonic()
        self.runtime.agent.warm_up()   # now, not at the first update: a stop would wait on it
        self.get_logger().info(f'ready to learn ({time.monotonic() - started:.1f} s to warm up)')
        self.lost_at_last_stop = self.runtime.lost_since_checkpoint(resumed) or {}
        if self.lost_at_last_stop:
            self.get_logger().warn(
                f'the last trainer in {folder} stopped without its final checkpoint (killed?): '
                f"its last {self.lost_at_last_stop['updates']} updates and "
                f"{self.lost_at_last_stop['transitions']} transitions were lost")
        self.guard = CallbackGuard(self.get_logger())
        guard = self.guard
        self.weights_pub = self.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS)
        self.training_pub = self.create_publisher(Float32MultiArray, '/ua2mdc/training',
                                                  TELEMETRY_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        self.learned_pubs, self.transition_subs = {}, {}
        for base in self.vehicles:
            self.learned_pubs[base] = self.create_publisher(UInt64, f'{base}/learned',
                                                            CONTROL_QOS)
            # raw: a message's size is checked before it is turned into Python objects, so a
            # flood of huge messages is refused cheaply and never held in memory
            self.transition_subs[base] = self.create_subscription(
                Float32MultiArray, f'{base}/transition',
                guard('transition', lambda data, v=base: self.on_transition(v, data)),
                TRANSITION_QOS, raw=True)
            self.create_subscription(
                String, f'{base}/episode',
                guard('episode', lambda data, v=base: self.on_episode(v, data)),
                EVENT_QOS, raw=True)
        self.tensorboard = None
        if p.tensorboard_dir:
            try:
                self.tensorboard = TensorBoardLog(p.tensorboard_dir)
            except RuntimeError as error:
                raise SystemExit(f'trainer_node: {error}')
            self.outcomes = OutcomeWindow()
            self.decisions = {v: DecisionMeans(time.monotonic) for v in self.vehicles}
            for base in self.vehicles:
                self.create_subscription(
                    Float32MultiArray, f'{base}/uncertainty',
                    guard('uncertainty', lambda msg, v=base: self.on_uncertainty(v, msg)),
                    TELEMETRY_QOS)
            self.logged_episodes = 0
        self.progress_due = self.create_guard_condition(guard('progress', self.on_progress))
        self.create_timer(PROGRESS_CHECK_S, guard('progress', self.on_progress))
        self.create_timer(p.checkpoint_every_s, guard('checkpoint', self.on_checkpoint_timer))
        self.last_checkpoint_failure = None   # (time, why): diagnostics ERROR for 10 s after it
        self.create_timer(1.0, guard('status', self.publish_status))
        self.last_published = self.runtime.agent.num_updates
        self.last_checkpoint = self.runtime.agent.num_updates
        self.reported = {}          # vehicle -> (handled count, time) last sent on learned
        self.learner_errors = 0
        self.last_learner_error = None   # (time, text): diagnostics ERROR for 10 s after it
        self.publish_weights()
        self.stop_learning = threading.Event()
        self.checkpoint_due = threading.Event()
        self.learner = threading.Thread(target=self.learn, name='learner', daemon=True)
        self.learner.start()

    def learn(self) -> None:
        """
        Run the learner thread.

        Store what arrived, pay owed updates, ship weights and write checkpoints when due (so the
        ROS thread never waits on them); idle briefly when there is nothing to do. An exception is
        logged and counted, and learning goes on.
        """
        flush_denormals()   # a per-thread setting: configure_cpu set it for the ROS thread only
        while not self.stop_learning.is_set():
            try:
                if self.runtime.learn_step():
                    self.progress_due.trigger()   # on_progress, in the ROS thread
                else:
                    self.stop_learning.wait(0.001)
                updates = self.runtime.agent.num_updates
                if updates - self.last_published >= self.publish_every:
                    self.publish_weights()
                if updates - self.last_checkpoint >= self.checkpoint_every or \
                        (self.checkpoint_due.is_set() and updates > self.last_checkpoint):
                    self.checkpoint_due.clear()
                    self.checkpoint()
            except Exception as error:  # noqa: B902 -- the learner must not die silently
                self.learner_errors += 1
                self.last_learner_error = (time.monotonic(), f'{type(error).__name__}: {error}')
                self.get_logger().error(f'update failed ({self.learner_errors} so far), going '
                                        f'on: {type(error).__name__}: {error}',
                                        throttle_duration_sec=5.0)
                self.stop_learning.wait(1.0)

    def on_transition(self, vehicle: str, data: bytes) -> None:
        try:
            if len(data) > self.max_message_bytes:
                self.runtime.refuse(vehicle)
                raise ValueError(f'{len(data):,} bytes, over max_message_bytes')
            msg = deserialize_message(data, Float32MultiArray)
            self.runtime.receive(vehicle, *from_multiarray(msg))
        except VehicleRefused as error:
            if error.first:  # one ERROR for the refusal, not one per message; diagnostics
                self.get_logger().error(str(error))   # stay ERROR until the vehicle leaves
        except ValueError as error:
            self.get_logger().warn(f'rejected transition from {vehicle}: {error}',
                                   throttle_duration_sec=2.0)

    def on_episode(self, vehicle: str, data: bytes) -> None:
        try:
            if len(data) > 2 * MAX_EVENT_CHARS:
                raise InterfaceError(f'episode event of {len(data):,} bytes, refused')
            event = parse_episode_event(deserialize_message(data, String).data)
            self.runtime.record_episode(vehicle, event)
        except VehicleRefused as error:
            self.runtime.vehicle(vehicle).events_refused += 1
            if error.first:
                self.get_logger().error(str(error))
            return
        except ValueError as error:  # InterfaceError is a ValueError
            self.runtime.vehicle(vehicle).events_refused += 1
            self.get_logger().warn(f'rejected episode event from {vehicle}: {error}',
                                   throttle_duration_sec=2.0)
            return
        if event['event'] == 'end' and self.tensorboard is not None:
            self.outcomes.add(event.get('outcome'), event.get('success') is True)
            self.logged_episodes += 1
            self.tensorboard.log(self.logged_episodes, self.decisions[vehicle].end_episode(
                event, self.runtime.last_metrics, self.outcomes.rates()))

    def on_uncertainty(self, vehicle: str, msg: Float32MultiArray) -> None:
        try:
            self.decisions[vehicle].add({k: v[0] for k, v in decode_segments(
                *from_multiarray(msg), UNCERTAINTY_LABELS).items()})
        except InterfaceError as error:
            self.get_logger().warn(f'bad uncertainty message: {error}', throttle_duration_sec=5.0)

    def on_progress(self) -> None:
        """
        Publish each paced vehicle's learned count.

        Tell each paced vehicle how far learning has come (on change, and every second so
        that a vehicle knows the trainer is there), once our reader has matched its writer:
        a paced vehicle starts only on a report, so nothing it sends goes unheard.
        """
        now = time.monotonic()
        for vehicle, publisher in self.learned_pubs.items():
            if self.transition_subs[vehicle].get_publisher_count() == 0:
                continue
            handled = self.runtime.vehicles[vehicle].handled
            last = self.reported.get(vehicle)
            if last is None or last[0] != handled or now - last[1] >= 1.0:
                publisher.publish(UInt64(data=handled))
                self.reported[vehicle] = (handled, now)

    def on_checkpoint_timer(self) -> None:
        self.checkpoint_due.set()   # the learner thread writes it

    def checkpoint(self, final: bool = False) -> bool:
        """Write latest.pt and resume.pt; a failure is counted and named, and learning goes on."""
        failure = self.runtime.checkpoint(final)
        self.last_checkpoint = self.runtime.agent.num_updates
        if failure is None:
            return True
        self.last_checkpoint_failure = (time.monotonic(), failure)
        self.get_logger().error(f'checkpoint not written ({self.runtime.checkpoint_failures} '
                                f'failures so far): {failure}', throttle_duration_sec=10.0)
        return False

    def publish_weights(self) -> None:
        started = time.monotonic()
        layout, payload = self.runtime.export_weights(self.key)
        self.weights_pub.publish(to_uint8_multiarray(layout, payload))
        self.last_published = self.runtime.agent.num_updates
        self.get_logger().info(
            f'shipped weights version {self.runtime.weights_version} '
            f'({len(payload) / 1e6:.1f} MB, '
            f'{(time.monotonic() - started) * 1e3:.0f} ms)', throttle_duration_sec=10.0)

    def publish_status(self) -> None:
        now = time.monotonic()
        self.runtime.notice_departures(now)
        try:
            self.runtime.write_progress()   # nothing without a checkpoint_dir
        except OSError:
            pass   # a full disk: the next checkpoint's failure is counted and says so
        stats = self.runtime.stats()
        self.training_pub.publish(to_float32_multiarray(
            *encode_segments((k, [telemetry_float(v)]) for k, v in stats.items())))
        level, message = self.guard.worst(*self.runtime.health(), now)
        if self.last_learner_error is not None and now - self.last_learner_error[0] <= 10.0:
            level, message = 'ERROR', f'update failed: {self.last_learner_error[1][:200]}'
        failure = self.last_checkpoint_failure
        if failure is not None and now - failure[0] <= 10.0:
            level, message = 'ERROR', f'checkpoint not written: {failure[1]}'
        overall = {k: telemetry_float(v) for k, v in stats.items() if not k.startswith('/')}
        statuses = [('ua2mdc: trainer_node', level, message,
                     {**overall, 'callback_errors': self.guard.total,
                      'learner_errors': self.learner_errors,
                      'checkpoint_failures': self.runtime.checkpoint_failures,
                      'parameter_changes_refused': self.parameter_guard.refused,
                      'updates_lost_at_last_stop': self.lost_at_last_stop.get('updates', 0),
                      'transitions_lost_at_last_stop':
                          self.lost_at_last_stop.get('transitions', 0)})]
        for vehicle, vehicle_stats in self.runtime.vehicles.items():
            statuses.append((f'ua2mdc: trainer_node {vehicle}', *vehicle_stats.health(),
                             vehicle_stats.stats()))
        self.diagnostics_pub.publish(diagnostic_array(self, statuses))

    def stop(self) -> None:
        self.stop_learning.set()
        self.learner.join(timeout=10.0)


def main(args=None) -> int:
    def on_exit(node):
        node.stop()
        if node.checkpoint(final=True) and node.runtime.checkpoint_dir is not None:
            node.get_logger().info(f'checkpoint written: {node.runtime.checkpoint_dir}')
        if node.tensorboard is not None:
            node.tensorboard.close()
    return run_node(args, TrainerNode, on_exit=on_exit)


if __name__ == '__main__':
    sys.exit(main())
