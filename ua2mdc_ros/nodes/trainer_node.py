# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
trainer_node: learns from the transitions of one or several vehicles, ships weights.

Subscribes: <vehicle>/transition, <vehicle>/episode and <vehicle>/uncertainty for each
vehicle namespace (the decisions: which weights flew a validation; with tensorboard_dir, their
mean CVaR and epistemic spread per episode go to TensorBoard with the episode's return, outcome
rates and losses). Publishes <vehicle>/validation (the signed requests of validation through
ROS: ua2mdc_ros.runtime.validation_flights) and
/ua2mdc/weights (UInt8MultiArray, reliable + transient-local, signed with the weights key:
ua2mdc_ros.wire.weights_auth), /ua2mdc/training (Float32MultiArray of training statistics, overall
and per vehicle), /diagnostics (one status for the learner, one per vehicle), and <vehicle>/learned
(UInt64: that vehicle's transitions this process is done with, for a vehicle that paces itself).
The node takes every transition in (ua2mdc_ros.runtime.vehicle_intake) and hands it to the learner,
which runs in a process of its own (ua2mdc_ros.runtime.learner_process): updates never wait on the
ROS thread, and the ROS thread never waits on updates. Checkpoints go to checkpoint_dir atomically
(best.pt: the best validation; without one, the best window of training episodes); on
restart the run resumes from resume.pt there; a stop writes the final checkpoint first.
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from policies.limits import DEFAULT_MAX_VALUE_ABS
from rclpy.duration import Duration
from std_msgs.msg import Float32MultiArray, String, UInt64, UInt8MultiArray
from ua2mdc_ros.logs.training_log import DecisionMeans, OutcomeWindow, TensorBoardLog
from ua2mdc_ros.ros.endpoints import WatchedNode
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, CONTROL_QOS, diagnostic_array, EVENT_QOS,
                                         LATCHED_QOS, LogThrottle, MemoryGiveBack, read_message,
                                         run_node, telemetry_float, TELEMETRY_QOS, TRANSITION_QOS)
from ua2mdc_ros.ros.parameters import declare_parameters, Parameter, ParameterGuard
from ua2mdc_ros.ros.ros_messages import (from_multiarray, read_decision, read_episode_event,
                                         to_float32_multiarray, to_uint8_multiarray)
from ua2mdc_ros.runtime.learner import learning_health
from ua2mdc_ros.runtime.learner_process import LearnerProcess
from ua2mdc_ros.runtime.learner_settings import LEARNER_PARAMETERS, learner_settings
from ua2mdc_ros.runtime.trainer_files import TrainerFiles
from ua2mdc_ros.runtime.validation_flights import TrainerValidation
from ua2mdc_ros.runtime.validation_rule import how_best_is_kept, SAFE_IN_A_ROW, Validation
from ua2mdc_ros.runtime.vehicle_intake import VehicleIntake, VehicleRefused
from ua2mdc_ros.wire.interface import encode_segments, InterfaceError
from ua2mdc_ros.wire.weights_auth import load_or_create_key

# Paced vehicles hear what was learned when it changes: the learner's news wake the ROS thread
# (a guard condition). A slow timer notices a vehicle's writer matching (the first report) and
# repeats the count each second.
PROGRESS_CHECK_S = 0.1
ERROR_SHOWN_S = 10.0    # a failed update or checkpoint keeps diagnostics at ERROR this long
WEIGHTS_ACK_S = 2.0     # a validation is asked once its weights reached every reader, or this


PARAMETERS = (
    *LEARNER_PARAMETERS,   # what the learner process is started with
    Parameter('vehicle_namespaces', ['/lander'], 'one or several vehicles to learn from '
              '(absolute names)', absolute=True),
    Parameter('max_observation_abs', DEFAULT_MAX_VALUE_ABS, 'transitions with an observation '
              'value beyond +- this are refused (counted)', 0.0, 1e30),
    Parameter('max_reward_abs', DEFAULT_MAX_VALUE_ABS, 'transitions with a reward beyond +- '
              'this are refused (counted)', 0.0, 1e30),
    Parameter('max_message_bytes', 65536, 'transition messages larger than this are refused '
              'before they are deserialised (counted)', 256, 1 << 30),
    Parameter('weights_topic', '/ua2mdc/weights', 'where the signed weights are shipped (an '
              'absolute name; several trainers on one domain: one each, and their policies '
              'follow it with their own `weights_topic`)', absolute=True),
    Parameter('weights_key_file', '', 'the key that signs the weights ("": '
              '$ROS_HOME/ua2mdc/weights.key, created on first use)'),
    Parameter('tensorboard_dir', '', 'log per-episode scalars to TensorBoard here ("": off)'),
)


class TrainerNode(WatchedNode):
    def __init__(self):
        super().__init__('trainer_node')
        p = declare_parameters(self, PARAMETERS)
        self.parameter_guard = ParameterGuard(self, PARAMETERS)
        vehicles = p.vehicle_namespaces
        self.max_message_bytes = p.max_message_bytes
        self.vehicles = [ns.rstrip('/') or '/' for ns in vehicles]
        if not vehicles:
            raise ValueError('vehicle_namespaces lists no vehicle: name at least one, such as '
                             '"[/lander]"')

        key, key_path, created = load_or_create_key(p.weights_key_file or None)
        self.get_logger().info(f"{'created' if created else 'using'} weights key {key_path}")
        self.guard = CallbackGuard(self.get_logger())
        self.memory = MemoryGiveBack()
        self.throttle = LogThrottle()
        guard = self.guard
        self.last_learner_error = None       # (time, text): diagnostics ERROR for a while
        self.last_checkpoint_failure = None  # (time, why): the same
        self.learner_news = self.create_guard_condition(guard('learner', self.on_learner_news))
        settings = learner_settings(key, **{q.name: getattr(p, q.name)
                                            for q in LEARNER_PARAMETERS})
        TrainerFiles(settings.checkpoint_dir).check_writable()   # at start, not at the first save
        self.learner = LearnerProcess(settings, self.learner_news.trigger, self.on_log)
        facts = self.learner.facts
        self.checkpoint_dir = facts['checkpoint_dir']
        self.lost_at_last_stop = facts['lost_at_last_stop']
        self.validation = TrainerValidation(key, facts['run'])
        self.training_done = False      # until_safe: safe, the vehicles asked to stop
        self.uncertainty_refused = 0    # malformed decisions of a vehicle's policy, read
        self.weights_unacked = 0        # validations asked before every reader had the weights
        if self.checkpoint_dir is not None:
            self.get_logger().info(how_best_is_kept(settings, self.checkpoint_dir))
        self.intake = VehicleIntake(settings.shape, self.vehicles,
                                    max_observation_abs=p.max_observation_abs,
                                    max_reward_abs=p.max_reward_abs, memory_size=p.buffer_size)
        self.forgone_seen = 0.0
        self.learner_gone_said = False
        self.weights_pub = self.create_publisher(UInt8MultiArray, p.weights_topic, LATCHED_QOS)
        self.training_pub = self.create_publisher(Float32MultiArray, '/ua2mdc/training',
                                                  TELEMETRY_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        self.learned_pubs, self.transition_subs, self.request_pubs = {}, {}, {}
        for base in self.vehicles:
            self.learned_pubs[base] = self.create_publisher(UInt64, f'{base}/learned',
                                                            CONTROL_QOS)
            self.request_pubs[base] = self.create_publisher(String, f'{base}/validation',
                                                            EVENT_QOS)
            # raw: read only while it counts (a validation flown, or TensorBoard)
            self.create_subscription(
                Float32MultiArray, f'{base}/uncertainty',
                guard('uncertainty', lambda data, v=base: self.on_uncertainty(v, data)),
                TELEMETRY_QOS, raw=True)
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
                self.learner.stop()
                raise SystemExit(f'trainer_node: {error}')
            self.outcomes = OutcomeWindow()
            self.decisions = {v: DecisionMeans(time.monotonic) for v in self.vehicles}
            self.logged_episodes = 0
        self.create_timer(PROGRESS_CHECK_S, guard('progress', self.publish_progress))
        self.create_timer(1.0, guard('status', self.publish_status))
        self.reported = {}          # vehicle -> (handled count, time) last sent on learned

    # -- what arrives from the vehicles ------------------------------------------------------
    def on_transition(self, vehicle: str, data: bytes) -> None:
        try:
            if len(data) > self.max_message_bytes:
                self.intake.refuse(vehicle)
                self.memory.note_refused(len(data))
                raise ValueError(f'{len(data):,} bytes, over max_message_bytes')
            try:
                msg = read_message(data, Float32MultiArray)
            except InterfaceError:
                self.intake.refuse(vehicle)    # counted as received and refused, unread
                raise
            self.intake.receive(vehicle, *from_multiarray(msg))
        except VehicleRefused as error:
            if error.first:  # one ERROR for the refusal, not one per message; diagnostics
                self.get_logger().error(str(error))   # stay ERROR until the vehicle leaves
        except ValueError as error:
            if self.throttle.due(f'rejected transition {vehicle}', 2.0):
                self.get_logger().warn(f'rejected transition from {vehicle}: {error}')
        self.learner.send(self.intake.take(), self.intake.take_forgotten())

    def on_episode(self, vehicle: str, data: bytes) -> None:
        event, learner_answers = None, False   # the learner answers a last episode it can ask
        try:
            event = read_episode_event(data)
            self.intake.record_episode(vehicle, event)
            self.follow_validation(vehicle, event)
            if 'validation' in event:
                return
            if event['event'] == 'end' and self.intake.vehicle(vehicle).vetted:
                able = self.validation.can_validate.get(vehicle, False)
                self.learner.end_episode(event.get('outcome') == 'crashed',
                                         event.get('success') is True, vehicle if able else None,
                                         last=event.get('last') is True)
                learner_answers = able
        except VehicleRefused as error:
            self.intake.vehicle(vehicle).events_refused += 1
            if error.first:
                self.get_logger().error(str(error))
            return
        except ValueError as error:  # InterfaceError is a ValueError
            self.intake.vehicle(vehicle).events_refused += 1
            if self.throttle.due(f'rejected episode event {vehicle}', 2.0):
                self.get_logger().warn(f'rejected episode event from {vehicle}: {error}')
            return
        finally:   # a vetted vehicle's held transitions; a refused one's taken back
            self.learner.send(self.intake.take(), self.intake.take_forgotten())
            if event is not None and event.get('last') is True and not learner_answers:
                self.release(vehicle)   # refused, or unvetted: no validation of it
        if event['event'] == 'end' and self.tensorboard is not None:
            self.outcomes.add(event.get('outcome'), event.get('success') is True)
            self.logged_episodes += 1
            self.tensorboard.log(self.logged_episodes, self.decisions[vehicle].end_episode(
                event, self.learner_metrics(), self.outcomes.rates()))

    def on_uncertainty(self, vehicle: str, data: bytes) -> None:
        flight = self.validation.flight
        validating = flight is not None and flight.vehicle == vehicle
        if self.tensorboard is None and not validating:
            return
        try:
            decision = read_decision(data)
            if validating:
                self.validation.on_decision(vehicle, int(decision['weights_version']),
                                            bool(decision['explore']))
            if self.tensorboard is not None:
                self.decisions[vehicle].add(decision)
        except InterfaceError as error:
            self.uncertainty_refused += 1
            if self.throttle.due('bad uncertainty message', 5.0):
                self.get_logger().warn(f'bad uncertainty message: {error}')

    # -- validation through ROS: ua2mdc_ros.runtime.validation_flights ----------------------
    def follow_validation(self, vehicle: str, event: dict) -> None:
        """Take a vehicle's event for the validation in flight (or its ability to fly one)."""
        if event['event'] == 'start' and 'validation' not in event:
            said = self.validation.note_start(vehicle, event)
            if said is not None:
                self.get_logger().info(said)
        self.on_verdict(self.validation.on_event(vehicle, event))

    def on_verdict(self, verdict) -> None:
        if verdict is None:
            return
        kind, flight, what = verdict
        if kind == 'scored':
            seconds = time.monotonic() - flight.began_at
            self.get_logger().info(f'validation {flight.request_id} flown in {seconds:.0f} s: '
                                   f'{flight.deployed_decisions} deployed decisions heard '
                                   f'({flight.deployed_decisions / max(seconds, 1e-3):.0f}/s)')
            self.learner.finish_validation(flight.request_id, what.to_dict())
            return
        self.get_logger().warn(f'validation {flight.request_id} void: {what}; shipping resumes')
        self.learner.finish_validation(flight.request_id, None)

    def on_validation_news(self, message: tuple) -> None:
        """Ask a validation of its vehicle, or take its score (and stop when safe, if asked)."""
        if message[0] == 'validate':
            request_id, episodes, version, training_episode, vehicle = message[1:]
            # its policy must hold the weights under test, shipped just before, when it begins
            if not self.weights_pub.wait_for_all_acked(Duration(seconds=WEIGHTS_ACK_S)):
                self.weights_unacked += 1
            self.request_pubs[vehicle].publish(String(data=self.validation.ask(
                request_id, vehicle, episodes, version, training_episode)))
            self.get_logger().info(f'validation {request_id}: {episodes} episodes of {vehicle} '
                                   f'with weights version {version}')
            return
        if message[0] == 'released':   # a vehicle's last episode, and no validation due there
            self.release(message[1])
            return
        row, validation, safe_in_a_row, safe_enough = message[1:]
        result = Validation.from_dict(validation)
        self.get_logger().info(f'validation after training episode {row["episode"]}: '
                               f'{result.summary()}' + (', the best so far: best.pt'
                                                        if row['best'] else '') +
                               (f', safe {safe_in_a_row} in a row' if row['safe'] else ''))
        if self.tensorboard is not None:
            self.tensorboard.log_validation(result.episode, result)
        if safe_enough and not self.training_done:
            self.get_logger().info(f'validation safe {SAFE_IN_A_ROW} times in a row '
                                   '(until_safe): training is done; asking the vehicles to stop')
            for publisher in self.request_pubs.values():
                publisher.publish(String(data=self.validation.stop_request('the run is safe')))
            self.training_done = True

    def release(self, vehicle: str) -> None:
        """Answer a vehicle's last episode that calls for no validation: it may stop."""
        self.request_pubs[vehicle].publish(String(data=self.validation.stop_request(
            'no validation due after its last episode')))

    # -- what the learner says ---------------------------------------------------------------
    def on_learner_news(self) -> None:
        """Log what the learner said, ship its newest weights, tell vehicles what it learned."""
        learner = self.learner
        while learner.logs:
            self.on_log(*learner.logs.popleft())
        if learner.weights:
            self.publish_weights(*learner.weights.popleft())
        while learner.validations:
            self.on_validation_news(learner.validations.popleft())
        self.intake.note_learned(learner.learned)
        self.publish_progress()
        if learner.exit_code is not None and not self.learner_gone_said:
            self.learner_gone_said = True
            if learner.exit_code == 0:   # a signal to it alone (or it beat ours): work kept
                self.get_logger().warn('the learner process stopped after its final checkpoint:'
                                       ' training has stopped; restart trainer_node to go on')
            else:
                self.get_logger().error(f'the learner process died (exit code '
                                        f'{learner.exit_code}): training has stopped; restart '
                                        'trainer_node (it resumes from its last checkpoint)')

    def on_log(self, level: str, text: str) -> None:
        logger, now = self.get_logger(), time.monotonic()
        if level == 'update_error':
            self.last_learner_error = (now, text)
            logger.error(f'update failed, going on: {text}', throttle_duration_sec=5.0)
        elif level == 'checkpoint_error':
            self.last_checkpoint_failure = (now, text)
            logger.error(f'checkpoint not written: {text}', throttle_duration_sec=10.0)
        elif level == 'warn':
            logger.warn(text)
        else:
            logger.info(text)

    def learner_metrics(self) -> dict:
        return self.learner.status[1] if self.learner.status else {}

    def publish_weights(self, layout, payload, version: int, milliseconds: float) -> None:
        self.weights_pub.publish(to_uint8_multiarray(layout, payload))
        self.get_logger().info(f'shipped weights version {version} ({len(payload) / 1e6:.1f} MB, '
                               f'{milliseconds:.0f} ms)', throttle_duration_sec=10.0)

    def publish_progress(self) -> None:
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
            handled = self.intake.vehicle(vehicle).handled
            last = self.reported.get(vehicle)
            if last is None or last[0] != handled or now - last[1] >= 1.0:
                publisher.publish(UInt64(data=handled))
                self.reported[vehicle] = (handled, now)

    def publish_status(self) -> None:
        now = time.monotonic()
        self.intake.notice_departures(now)
        self.on_verdict(self.validation.check(now))
        learned, metrics, counters = self.learner.status or ({}, {}, {})
        stats = {**learned, **self.intake.stats(),
                 'queued_transitions': self.intake.handed - counters.get('stored_here', 0)}
        if learned:   # the same statistics in every message: from the learner's first report
            self.training_pub.publish(to_float32_multiarray(
                *encode_segments((k, [telemetry_float(v)]) for k, v in stats.items())))
        level, message = ('OK', 'waiting for the learner') if not learned else \
            learning_health(learned, metrics, self.forgone_seen)
        self.forgone_seen = learned.get('updates_forgone', 0.0)
        intake_level, intake_message = self.intake.health()
        if level == 'OK' and intake_level != 'OK':
            level, message = intake_level, intake_message
        level, message = self.guard.worst(level, message, now)
        for failure, what in ((self.last_learner_error, 'update failed'),
                              (self.last_checkpoint_failure, 'checkpoint not written')):
            if failure is not None and now - failure[0] <= ERROR_SHOWN_S:
                level, message = 'ERROR', f'{what}: {failure[1][:200]}'
        if self.learner.exit_code is not None:
            level, message = 'ERROR', (f'the learner process ended (exit code '
                                       f'{self.learner.exit_code}): training has stopped; '
                                       'restart trainer_node')
        overall = {k: telemetry_float(v) for k, v in stats.items() if not k.startswith('/')}
        statuses = [('ua2mdc: trainer_node', level, message,
                     {**overall, 'callback_errors': self.guard.total,
                      'learner_errors': counters.get('learner_errors', 0),
                      'checkpoint_failures': counters.get('checkpoint_failures', 0),
                      'parameter_changes_refused': self.parameter_guard.refused,
                      'updates_lost_at_last_stop': self.lost_at_last_stop.get('updates', 0),
                      'transitions_lost_at_last_stop':
                          self.lost_at_last_stop.get('transitions', 0),
                      'uncertainty_refused': self.uncertainty_refused,
                      'validation_weights_unacked': self.weights_unacked,
                      **self.validation.status_values()})]
        for vehicle, vehicle_stats in self.intake.vehicles.items():
            statuses.append((f'ua2mdc: trainer_node {vehicle}', *vehicle_stats.health(),
                             vehicle_stats.stats()))
        self.diagnostics_pub.publish(diagnostic_array(self, statuses))
        self.memory.due()


def main(args=None) -> int:
    def on_exit(node):
        failure = node.learner.stop()   # its final checkpoint first
        if failure is not None:
            node.get_logger().error(f'final checkpoint not written: {failure}')
        elif node.learner.stopped_while_starting:
            node.get_logger().info('stopped while the learner was warming up: nothing learned, '
                                   'nothing to save')
        elif node.checkpoint_dir is not None:
            node.get_logger().info(f'checkpoint written: {node.checkpoint_dir}')
        if node.tensorboard is not None:
            node.tensorboard.close()
    # until_safe: done once the vehicles were asked to stop (the requests' delivery awaited)
    return run_node(args, TrainerNode, done=lambda node: node.training_done, on_exit=on_exit,
                    deliver_s=3.0)


if __name__ == '__main__':
    sys.exit(main())
