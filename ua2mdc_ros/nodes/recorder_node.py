# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Recorder: writes a flight to an MCAP file that Foxglove and `ros2 bag` open.

Records the vehicle's observation, command, transition, episode, conditions and odom, and
/ua2mdc/uncertainty, /ua2mdc/training and /diagnostics (ua2mdc_ros.logs.recording.RECORDED_TOPICS),
as serialised CDR with their ROS 2 schemas. Stops after `episodes` landings (sooner at the
vehicle's `stop` event: no more will come) or on Ctrl-C, and closes the file either way. Its
status on /diagnostics (`ua2mdc: recorder`, 1 Hz) counts the landings, the messages written and
those not recorded (sent after the last landing).

    ros2 run ua2mdc_ros recorder --ros-args -p output:=flight.mcap
    python -m ua2mdc_ros.logs.recording flight.mcap     # the landings again, from the file
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from ua2mdc_ros.logs.recording import FlightWriter, RECORDED_TOPICS
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, diagnostic_array, LATCHED_QOS, qos,
                                         run_node, TELEMETRY_QOS)
from ua2mdc_ros.ros.parameters import declare_parameters, Parameter, ParameterGuard

# deep and reliable: a recorder that falls behind for a moment must not lose messages
RECORDING_QOS = qos(depth=1000)
# Topics are delivered each on its own, so the last end event can arrive after messages sent
# later (a reliable topic's lost sample waits for a retransmission): during the last landing
# the recorder holds what it receives until that end event comes, then writes what was sent
# before it and drops (and counts) the rest. After it, the recorder drains what is still queued
# for it (a loaded machine can leave it seconds behind) the same way, and stops once no message
# came for QUIET_S, but not before LINGER_MIN_S nor after LINGER_MAX_S (1 Hz statistics and
# diagnostics never go quiet for long).
QUIET_S, LINGER_MIN_S, LINGER_MAX_S = 0.5, 1.0, 10.0


def message_class(type_name: str):
    import importlib
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


PARAMETERS = (
    Parameter('output', '', 'MCAP file ("": `flight_<date>_<time>.mcap` in the working folder)'),
    Parameter('episodes', 0, 'stop (and close the file) after this many landings (0: at '
              'Ctrl-C)', 0, 1_000_000),
)


class RecorderNode(Node):
    def __init__(self):
        super().__init__('recorder', namespace='lander')
        p = declare_parameters(self, PARAMETERS)
        self.parameter_guard = ParameterGuard(self, PARAMETERS)
        self.expected = p.episodes
        path = p.output or time.strftime('flight_%Y%m%d_%H%M%S.mcap')
        self.writer = FlightWriter(path)
        self.landings = 0
        self.landed_all_at = None   # monotonic time the last expected landing was recorded
        self.last_end_sent = None   # its end event's source timestamp (ns)
        self.after_last_landing = 0   # messages sent after it: not recorded
        self.held = []   # (sent, topic, type, data, log time) received during the last landing
        self.last_message_at = time.monotonic()
        self.guard = guard = CallbackGuard(self.get_logger())
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        self.subscriptions_by_topic = {}
        for topic, type_name in RECORDED_TOPICS:
            name = self.resolve_topic_name(topic)
            profile = LATCHED_QOS if topic == 'conditions' else RECORDING_QOS
            self.subscriptions_by_topic[name] = self.create_subscription(
                message_class(type_name), topic,
                guard(topic, self.make_callback(name, type_name), with_info=True), profile,
                raw=True)
        self.create_timer(1.0, guard('diagnostics', self.publish_diagnostics))
        self.get_logger().info(f'recording {len(RECORDED_TOPICS)} topics to {path}')

    def make_callback(self, topic: str, type_name: str):
        def on_message(data: bytes, info) -> None:
            self.last_message_at = time.monotonic()
            record = (info['source_timestamp'], topic, type_name, data,
                      self.get_clock().now().nanoseconds)
            if self.last_end_sent is not None:   # draining after the last landing
                self.keep_if_before_last_end(record)
                return
            # an end event's JSON holds "event": "end" (no other field has that value), so the
            # CDR bytes tell without decoding them
            is_end = topic.endswith('/episode') and b'"end"' in data
            # the vehicle's `stop`: it has flown all its episodes, no more landings will come
            stopped = topic.endswith('/episode') and b'"stop"' in data
            if is_end:
                self.landings += 1
            if self.expected and self.landings >= self.expected - 1:
                self.held.append(record)
            else:
                self.writer.write(*record[1:])
            if self.expected and (is_end and self.landings == self.expected or stopped):
                if stopped:
                    self.get_logger().info(f'the vehicle stopped after {self.landings} of the '
                                           f'{self.expected} landings this recorder waited for')
                self.landed_all_at = self.last_message_at
                self.last_end_sent = record[0]
                held, self.held = self.held, []
                for kept in held:
                    self.keep_if_before_last_end(kept)
        return on_message

    def keep_if_before_last_end(self, record) -> None:
        """Write a message sent up to the last end event; count one sent after it."""
        if record[0] > self.last_end_sent:
            self.after_last_landing += 1
        else:
            self.writer.write(*record[1:])

    def status(self):
        """Return the recorder's (level, message, values) for /diagnostics."""
        if self.last_end_sent is None:
            message = f'recording to {self.writer.path}'
        else:
            message = f'landing {self.expected} recorded; finishing {self.writer.path}'
        level, message = self.guard.worst('OK', message, time.monotonic())
        values = {'landings': self.landings, 'landings_expected': self.expected,
                  'messages_written': sum(self.writer.counts.values()),
                  'messages_held': len(self.held),
                  'sent_after_last_landing_not_recorded': self.after_last_landing,
                  # what it hears: a topic with no publisher matched yet records nothing
                  'topics_with_publishers': ' '.join(
                      name for name, sub in self.subscriptions_by_topic.items()
                      if sub.get_publisher_count() > 0),
                  'callback_errors': self.guard.total,
                  'parameter_changes_refused': self.parameter_guard.refused}
        return level, message, values

    def publish_diagnostics(self) -> None:
        level, message, values = self.status()
        self.diagnostics_pub.publish(
            diagnostic_array(self, [('ua2mdc: recorder', level, message, values)]))

    @property
    def done(self) -> bool:
        if self.landed_all_at is None:
            return False
        now = time.monotonic()
        lingered = now - self.landed_all_at
        return lingered >= LINGER_MAX_S or (lingered >= LINGER_MIN_S and
                                            now - self.last_message_at >= QUIET_S)

    def close(self) -> None:
        for record in self.held:   # stopped before the last landing: all of it is the flight
            self.writer.write(*record[1:])
        self.held = []
        self.writer.close()
        counts = ', '.join(f'{t} {n}' for t, n in sorted(self.writer.counts.items()))
        after = (f'; {self.after_last_landing} messages sent after landing {self.expected} '
                 'not recorded') if self.after_last_landing else ''
        self.get_logger().info(f'wrote {self.writer.path}: {counts or "no messages"}{after}')


def main(args=None) -> int:
    return run_node(args, RecorderNode, done=lambda node: node.done,
                    on_exit=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
