# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
sim_bridge: the windy Lunar Lander (or the point mass) as a ROS 2 vehicle.

Publishes (relative to the vehicle namespace, default /lander): observation, transition (with
its seq), episode (start and end of each episode; 'hold' while pacing holds it, 'stop' once it
has finished), conditions (lander), odom. Subscribes: command, learned (the trainer's
count of this vehicle's transitions learned, for pacing) and validation (the trainer's signed
requests: fly validation episodes, or stop; ua2mdc_ros.wire.validation_request). Modes:
lockstep (step when the command for the latest observation arrives; for training) and realtime
(a timer at rate_hz holds the latest command). A command timeout applies fallback_command and
counts it. When to step is decided by sim_bridge/stepping.py, what a step does by
sim_bridge/bridge.py; this node only converts messages.
"""

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from sim_bridge.bridge import make_vehicle, VehicleBridge, VEHICLES
from sim_bridge.stepping import Stepper, STEPPING_MODES, WORD_LIMIT_S
from sim_bridge.windy_lander import SCENARIOS
from std_msgs.msg import Float32MultiArray, String, UInt64
from ua2mdc_ros.ros.endpoints import WatchedNode
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, CONTROL_QOS, diagnostic_array, EVENT_QOS,
                                         LATCHED_QOS, LogThrottle, read_message, run_node,
                                         TELEMETRY_QOS, TRANSITION_QOS)
from ua2mdc_ros.ros.parameters import declare_parameters, Parameter, ParameterGuard
from ua2mdc_ros.ros.ros_messages import from_multiarray, to_float32_multiarray
from ua2mdc_ros.wire.interface import (COMMAND_LABEL, CONDITION_LABELS, decode_segments,
                                       decode_vector, encode_segments, encode_transition,
                                       episode_event, InterfaceError, OBSERVATION_LABEL)
from ua2mdc_ros.wire.validation_request import MAX_REQUEST_CHARS, RequestGate
from ua2mdc_ros.wire.weights_auth import load_or_create_key

PARAMETERS = (
    Parameter('vehicle', 'lander', '`lander` (windy Lunar Lander) or `point_mass` (the second '
              'vehicle: sim_bridge/point_mass.py)', choices=VEHICLES),
    Parameter('seed', 0, 'env seed of the first episode; seeds the condition schedule too'),
    Parameter('scenario', 'variable', 'wind conditions per episode (lander): `variable` '
              '(Table I), `extreme` (wind 20, turbulence 2), `fixed` (wind_power, '
              'turbulence_power), `heavy` (extreme wind, gravity -11.5: never met in training)',
              choices=SCENARIOS),
    Parameter('wind_power', 10.0, 'wind power with scenario `fixed`', 0.0, 20.0),
    Parameter('turbulence_power', 1.0, 'turbulence power with scenario `fixed`', 0.0, 2.0),
    Parameter('episodes', 0, 'stop after this many episodes (0: never)', 0, 1_000_000),
    Parameter('mode', 'lockstep', '`lockstep` (step on each command; training) or `realtime` '
              '(a timer at `rate_hz` holds the latest command)', choices=STEPPING_MODES),
    Parameter('rate_hz', 50.0, 'real-time step rate (the env runs at 50 Hz)', 1.0, 1000.0),
    Parameter('command_timeout_s', 0.5, 'no command for this long: apply `fallback_command`, '
              'count it', 0.001, 60.0),
    Parameter('fallback_command', [], 'applied on a command timeout; [] the middle of the '
              "vehicle's bounds (the lander's [0, 0], engines off); checked against the "
              "vehicle's size and bounds at start"),
    Parameter('frame_id', 'world', 'frame of the odometry'),
    Parameter('max_unlearned', 4, 'lockstep: hold the next observation while more than this '
              "many transitions await the trainer's updates (`learned`), so training through "
              'ROS keeps one update per step; only once a trainer has reported (no trainer, no '
              'wait); 0: never wait. It steps on after 10 s of trainer silence', 0, 1_000_000),
    Parameter('wait_for_trainer', False, 'paced: begin only once a trainer listens and has '
              'reported on `learned`, however long discovery takes (training through ROS); '
              'false: begin without one if none is on the graph yet (the demo)'),
    Parameter('wait_for_readers', 1, 'begin only once this many readers listen to `observation` '
              '(the policy; 2 with a recorder that must hold the flight from its first step, '
              'however long discovery takes)', 1, 1000),
    Parameter('accept_validation', True, "fly validation episodes on a trainer's signed "
              'request (the episodes `train --validate-every` flies, no transitions sent), and '
              "selection episodes on choose_policy's; false: the vehicle says it cannot"),
    Parameter('weights_key_file', '', "the key that signs the trainer's requests, the weights "
              'key ("": $ROS_HOME/ua2mdc/weights.key)'),
)


DISCOVERY_SETTLE_S = 1.0   # the graph must look ready this long before the first step
UNMATCHED_WAIT_S = 5.0     # at most this long for readers our writers have not matched


class SimBridgeNode(WatchedNode):
    def __init__(self):
        super().__init__('sim_bridge', namespace='lander')
        p = declare_parameters(self, PARAMETERS)
        self.parameter_guard = ParameterGuard(self, PARAMETERS)
        self.frame_id = p.frame_id
        fixed = p.scenario == 'fixed'
        env = make_vehicle(p.vehicle, p.scenario, p.wind_power if fixed else None,
                           p.turbulence_power if fixed else None)
        self.bridge = VehicleBridge(
            env, p.seed, p.episodes, p.fallback_command,
            (lambda scenario: make_vehicle(p.vehicle, scenario)) if p.accept_validation
            else None)
        self.bridge.word_expected = self.trainer_may_ask
        self.weights_key_file = p.weights_key_file
        self.requests = RequestGate(None)   # its key is read at the first request
        self.requests_taken = 0
        self.stepper = Stepper(self.bridge, p.mode, p.command_timeout_s, p.max_unlearned,
                               self.publish_observation, self.publish_step,
                               lambda text: self.get_logger().warn(text,
                                                                   throttle_duration_sec=2.0),
                               self.announce_hold)
        if p.wait_for_trainer and not self.stepper.paced:
            raise ValueError('wait_for_trainer needs a paced bridge (mode lockstep, '
                             'max_unlearned > 0)')
        self.wait_for_trainer = p.wait_for_trainer
        self.wait_for_readers = p.wait_for_readers
        self.observation_pub = self.create_publisher(Float32MultiArray, 'observation',
                                                     CONTROL_QOS)
        self.transition_pub = self.create_publisher(Float32MultiArray, 'transition',
                                                    TRANSITION_QOS)
        self.episode_pub = self.create_publisher(String, 'episode', EVENT_QOS)
        self.conditions_pub = self.create_publisher(Float32MultiArray, 'conditions', LATCHED_QOS)
        self.odom_pub = self.create_publisher(Odometry, 'odom', TELEMETRY_QOS)
        self.vehicle_publishers = (self.observation_pub, self.transition_pub, self.episode_pub,
                                   self.conditions_pub, self.odom_pub)
        self.guard = CallbackGuard(self.get_logger())
        self.throttle = LogThrottle()
        self.create_subscription(Float32MultiArray, 'command',
                                 self.guard('command', self.on_command), CONTROL_QOS)
        if p.accept_validation:
            self.create_subscription(String, 'validation',
                                     self.guard('validation', self.on_request), EVENT_QOS,
                                     raw=True)
        if self.stepper.paced:
            self.create_subscription(UInt64, 'learned',
                                     self.guard('learned', self.on_learned), CONTROL_QOS)
            # whether its policy explores: only then does a trainer pace this vehicle
            self.create_subscription(Float32MultiArray, 'uncertainty',
                                     self.guard('uncertainty', self.on_uncertainty),
                                     TELEMETRY_QOS)
        self.started = False
        self.ready_since = None   # when a policy (and, paced, the trainer) was first all there
        self.started_unmatched = []   # topics begun without a reader discovery never matched
        self.outcomes = {'crashed': 0, 'landed': 0, 'timed_out': 0}
        self.rejected_seen = 0   # rejected commands at the last status: WARN for new ones
        self.bad_uncertainty = 0   # malformed uncertainty messages refused (paced: its mode)
        self.successes = 0
        period = 1.0 / p.rate_hz if p.mode == 'realtime' else 0.01
        self.timer = self.create_timer(period, self.guard('step', self.on_timer))
        # what it refused and replaced, counted where an operator looks (issue 44.8)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        self.create_timer(1.0, self.guard('diagnostics', self.publish_diagnostics))
        self.get_logger().info(
            f'{p.mode} bridge, {p.vehicle}, scenario {p.scenario}, seed {p.seed}, episodes '
            f'{p.episodes or "unlimited"}; waiting for a policy on '
            f'{self.resolve_topic_name("command")}')

    @property
    def finished(self) -> bool:
        return self.stepper.finished

    # -- callbacks ---------------------------------------------------------------------------
    def on_command(self, msg: Float32MultiArray) -> None:
        try:
            layout, data = from_multiarray(msg)
            command = self.bridge.check_command(
                decode_vector(layout, data, COMMAND_LABEL, self.bridge.action_low.size))
        except (InterfaceError, ValueError) as error:
            self.bridge.rejected_commands += 1
            if self.throttle.due('rejected command', 2.0):
                self.get_logger().warn(f'rejected command: {error}')
            return
        self.stepper.on_command(command, time.monotonic())

    def on_request(self, data: bytes) -> None:
        """Take a trainer's signed request: fly a validation next, or stop after this episode."""
        try:
            if self.requests.key is None:
                try:
                    self.requests.key = load_or_create_key(self.weights_key_file or None)[0]
                except ValueError as error:
                    self.get_logger().error(f'no key to check requests with: {error}',
                                            throttle_duration_sec=30.0)
            try:
                text = read_message(data, String, 2 * MAX_REQUEST_CHARS).data
            except InterfaceError:
                text = ''   # unreadable or oversized: the gate refuses it (and counts it)
            request = self.requests.accept(text)
        except InterfaceError as error:
            if self.throttle.due('refused request', 5.0):
                self.get_logger().warn(f'refused a request ({self.requests.refused} so far): '
                                       f'{error}')
            return
        self.requests_taken += 1
        if request['request'] == 'stop':
            self.get_logger().info(f"the trainer asks to stop: {request.get('reason', '')}")
            self.bridge.request_stop(str(request.get('reason', 'the trainer asked')))
        elif self.bridge.request_validation(request['id'], request['episodes'],
                                            request['weights_version'], request['seed']):
            self.get_logger().info(f"validation {request['id']}: {request['episodes']} episodes "
                                   'after this one')
        else:
            self.get_logger().info(f"validation {request['id']} not flown: one is already due")

    def on_learned(self, msg: UInt64) -> None:
        self.stepper.on_learned(msg.data, time.monotonic())

    def on_uncertainty(self, msg: Float32MultiArray) -> None:
        try:
            explore = decode_segments(*from_multiarray(msg), ['explore'])['explore']
            if explore.size != 1:
                raise InterfaceError(f'explore has {explore.size} values, not 1')
        except InterfaceError as error:
            self.bad_uncertainty += 1
            if self.throttle.due('bad uncertainty message', 5.0):
                self.get_logger().warn(f'bad uncertainty message: {error}')
            return
        self.stepper.on_policy_mode(bool(explore[0]), time.monotonic())

    def on_timer(self) -> None:
        if not self.started:
            self.try_start()
        else:
            self.stepper.on_tick(time.monotonic())

    # -- publishing --------------------------------------------------------------------------
    def try_start(self) -> None:
        """
        Begin once a policy listens and speaks, so the first observation is not lost.

        Also once every reader the graph lists on our topics (a monitor, a recorder started
        before us) is matched by our writer: what is sent before discovery matches the two never
        reaches it, and a monitor that missed a landing would wait for it forever. A reader that
        never matches (a QoS our writer cannot serve) holds the start UNMATCHED_WAIT_S at most;
        the bridge then begins and says which topics it begins without.

        Paced, also once a trainer on the graph (a node publishing `learned`) can hear
        `transition` (`trainer_not_ready`). Discovery announces a node's publishers and
        subscriptions separately, so a reader can appear a moment after the policy: the bridge
        begins only once all this has held for DISCOVERY_SETTLE_S. A bridge that discovers the
        graph slower than that would miss the trainer and begin: `wait_for_trainer` makes it
        wait for one however long that takes.
        """
        now = time.monotonic()
        if (self.observation_pub.get_subscription_count() < self.wait_for_readers
                or self.count_publishers(self.resolve_topic_name('command')) == 0
                or self.stepper.paced and self.trainer_not_ready()):
            self.ready_since = None
            return
        if self.ready_since is None:
            self.ready_since = now
        unmatched = self.unmatched_topics()
        if unmatched and now - self.ready_since < UNMATCHED_WAIT_S:
            return
        if now - self.ready_since < DISCOVERY_SETTLE_S:
            return
        if unmatched:   # a fallback, said and counted
            self.started_unmatched = unmatched
            self.get_logger().warn(
                f'beginning without readers that never matched on {", ".join(unmatched)} '
                f'after {UNMATCHED_WAIT_S:.0f} s (a QoS this bridge cannot serve?)')
        self.started = True
        self.publish_event(self.bridge.start_episode())
        self.stepper.start(now)

    def unmatched_topics(self) -> list:
        """Our topics with a reader on the graph that our writer has not matched yet."""
        return [pub.topic_name for pub in self.vehicle_publishers
                if pub.get_subscription_count() < self.count_subscribers(pub.topic_name)]

    def trainer_may_ask(self) -> bool:
        """Whether a trainer (or choose_policy) may ask a validation: one writes requests."""
        return self.count_publishers(self.resolve_topic_name('validation')) > 0

    def trainer_not_ready(self) -> bool:
        """
        Whether a trainer is on the graph but could still miss what we send.

        Ready once discovery has matched its reader and our writer both ways: the graph lists a
        reader before our writer has matched it, so our side is checked by the writer's match
        count, and the trainer reports on `learned` only once its reader has matched a writer,
        so its side by that first report.
        """
        def nodes(infos):
            return {(info.node_namespace, info.node_name) for info in infos}
        topic = self.resolve_topic_name('transition')
        trainers = nodes(self.get_publishers_info_by_topic(self.resolve_topic_name('learned')))
        readers = self.get_subscriptions_info_by_topic(topic)
        trainer_readers = sum((r.node_namespace, r.node_name) in trainers for r in readers)
        waiting = (bool(trainers) or self.wait_for_trainer) and (
            trainer_readers == 0 or self.transition_pub.get_subscription_count() < trainer_readers
            or self.stepper.pacing.reported is None)
        if waiting:   # said once, so a trainer that never listens is not a silent stall
            # a participant discovered before its node's name is '_NODE_NAME_UNKNOWN_'
            names = ', '.join(name for _, name in sorted(trainers)
                              if name != '_NODE_NAME_UNKNOWN_') or 'none named on the graph yet'
            self.get_logger().info(f'waiting for the trainer ({names}) to listen on {topic} '
                                   'and report on learned', once=True)
        return waiting

    def publish_step(self, output) -> None:
        if output.transition is not None:     # None: a validation episode's step
            self.transition_pub.publish(to_float32_multiarray(
                *encode_transition(*output.transition, seq=output.seq)))
        for event in output.events:
            self.publish_event(event)
        if output.finished:
            self.episode_pub.publish(String(data=episode_event(
                'stop', reason=self.bridge.stop_reason or 'episodes done')))
            self.log_summary()

    def announce_hold(self, held_s: float) -> None:
        """Say that pacing holds the vehicle, so its policy stands by (no fallback command)."""
        self.episode_pub.publish(String(data=episode_event('hold', held_s=round(held_s, 3))))

    def publish_observation(self, observation) -> None:
        self.observation_pub.publish(
            to_float32_multiarray(*encode_segments([(OBSERVATION_LABEL, observation)])))
        self.publish_odometry()

    def publish_event(self, event: dict) -> None:
        fields = {k: v for k, v in event.items() if k != 'event'}
        self.episode_pub.publish(String(data=episode_event(event['event'], **fields)))
        if event['event'] == 'start':
            if all(label in event for label in CONDITION_LABELS):
                self.conditions_pub.publish(to_float32_multiarray(*encode_segments(
                    (label, [event[label]]) for label in CONDITION_LABELS)))
        elif 'validation' in event:
            self.get_logger().info(
                f"validation {event['validation']} episode {event['validation_episode'] + 1}/"
                f"{event['validation_episodes']} ({event['scenario']}): {event['outcome']}, "
                f"return {event['return']:.1f}", throttle_duration_sec=5.0)
        else:
            if event.get('last'):
                self.get_logger().info("last episode flown: awaiting the trainer's word (a "
                                       'validation to fly, or stop), '
                                       f'{WORD_LIMIT_S:.0f} s at most')
            self.outcomes[event['outcome']] += 1
            self.successes += int(event['success'])
            wind = (f", wind {event['wind_power']:.1f} / turbulence "
                    f"{event['turbulence_power']:.2f}" if 'wind_power' in event else '')
            self.get_logger().info(
                f"episode {event['episode']}: {event['outcome']}, return {event['return']:.1f}, "
                f"{event['steps']} steps{wind}")

    def publish_odometry(self) -> None:
        # volatile telemetry: a reader that comes later gets the next one all the same; unread,
        # building and sending it was 9 % of a validation flight's bridge (py-spy, 2026-12-25)
        if self.odom_pub.get_subscription_count() == 0:
            return
        x, y, angle, vx, vy, wz = self.bridge.odometry()
        msg = Odometry()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.frame_id
        msg.child_frame_id = self.get_namespace().strip('/') or 'vehicle'
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        msg.pose.pose.orientation = Quaternion(z=math.sin(angle / 2), w=math.cos(angle / 2))
        msg.twist.twist.linear.x, msg.twist.twist.linear.y = vx, vy
        msg.twist.twist.angular.z = wz
        self.odom_pub.publish(msg)

    def status(self):
        """Return the bridge's (level, message, values) for /diagnostics."""
        bridge, stepper = self.bridge, self.stepper
        if not self.started:
            level, message = 'OK', 'waiting for a policy (and, paced, its trainer)'
        elif stepper.finished:
            level, message = 'OK', f'finished: {bridge.episode} episodes'
        elif stepper.held is not None:
            level, message = 'OK', 'held for the trainer (paced)'
        elif bridge.awaiting_word:
            level, message = 'OK', "last episode flown: awaiting the trainer's word"
        elif bridge.validation is not None:
            level, message = 'OK', (f"validation {bridge.validation['id']}: episode "
                                    f"{bridge.validation['index'] + 1} of "
                                    f"{len(bridge.validation['plan'])}")
        else:
            level, message = 'OK', f'episode {bridge.episode}'
        if bridge.rejected_commands > self.rejected_seen:
            level, message = 'WARN', f'{bridge.rejected_commands} commands rejected so far'
        self.rejected_seen = bridge.rejected_commands
        level, message = self.guard.worst(level, message, time.monotonic())
        values = {'episodes': bridge.episode, **self.outcomes, 'successes': self.successes,
                  'fallback_commands': bridge.fallbacks,
                  'rejected_commands': bridge.rejected_commands,
                  'bad_uncertainty_messages': self.bad_uncertainty,
                  'begun_without_readers_on': ' '.join(self.started_unmatched),
                  'paced': stepper.paced, 'policy_deploys': stepper.pacing.policy_deploys,
                  'validation_episodes': bridge.validation_episodes_flown,
                  'requests_taken': self.requests_taken,
                  'requests_refused': self.requests.refused,
                  'finished_without_word': bridge.word_missed,
                  'callback_errors': self.guard.total,
                  'parameter_changes_refused': self.parameter_guard.refused}
        return level, message, values

    def publish_diagnostics(self) -> None:
        self.diagnostics_pub.publish(
            diagnostic_array(self, [('ua2mdc: sim_bridge', *self.status())]))

    def log_summary(self) -> None:
        n = sum(self.outcomes.values())
        self.get_logger().info(
            f'{n} episodes: {self.outcomes["landed"]} landed, {self.outcomes["crashed"]} crashed, '
            f'{self.outcomes["timed_out"]} timed out, {self.successes} successes; '
            f'{self.bridge.fallbacks} fallback commands, {self.bridge.rejected_commands} rejected')


def main(args=None) -> int:
    return run_node(args, SimBridgeNode, done=lambda node: node.finished,
                    on_exit=lambda node: node.bridge.close(), deliver_s=3.0,
                    events_executor=True)


if __name__ == '__main__':
    sys.exit(main())
