# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Recorder: writes a flight to an MCAP file that Foxglove and `ros2 bag` open.

Records the vehicle's observation, command, transition, episode, conditions and odom, and
/ua2mdc/uncertainty, /ua2mdc/training and /diagnostics (ua2mdc_ros.recording.RECORDED_TOPICS),
as serialised CDR with their ROS 2 schemas. Stops after `episodes` landings or on Ctrl-C, and
closes the file either way.

    ros2 run ua2mdc_ros recorder --ros-args -p output:=flight.mcap
    python -m ua2mdc_ros.recording flight.mcap     # the landings again, from the file
"""

import sys
import time

from rclpy.node import Node
from ua2mdc_ros.node_helpers import CallbackGuard, LATCHED_QOS, qos, run_node
from ua2mdc_ros.parameters import declare_parameters, Parameter
from ua2mdc_ros.recording import FlightWriter, RECORDED_TOPICS

# deep and reliable: a recorder that falls behind for a moment must not lose messages
RECORDING_QOS = qos(depth=1000)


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
        self.expected = p.episodes
        path = p.output or time.strftime('flight_%Y%m%d_%H%M%S.mcap')
        self.writer = FlightWriter(path)
        self.landings = 0
        self.done = False
        guard = CallbackGuard(self.get_logger())
        for topic, type_name in RECORDED_TOPICS:
            name = self.resolve_topic_name(topic)
            profile = LATCHED_QOS if topic == 'conditions' else RECORDING_QOS
            self.create_subscription(message_class(type_name), topic,
                                     guard(topic, self.make_callback(name, type_name)), profile,
                                     raw=True)
        self.get_logger().info(f'recording {len(RECORDED_TOPICS)} topics to {path}')

    def make_callback(self, topic: str, type_name: str):
        def on_message(data: bytes) -> None:
            self.writer.write(topic, type_name, data, self.get_clock().now().nanoseconds)
            # an end event's JSON holds "event": "end" (no other field has that value), so the
            # CDR bytes tell without decoding them
            if topic.endswith('/episode') and b'"end"' in data:
                self.landings += 1
                self.done = bool(self.expected) and self.landings >= self.expected
        return on_message

    def close(self) -> None:
        self.writer.close()
        counts = ', '.join(f'{t} {n}' for t, n in sorted(self.writer.counts.items()))
        self.get_logger().info(f'wrote {self.writer.path}: {counts or "no messages"}')


def main(args=None) -> int:
    # linger: the policy's last uncertainty message may arrive just after the end event
    return run_node(args, RecorderNode, done=lambda node: node.done,
                    on_exit=lambda node: node.close(), linger_s=1.0)


if __name__ == '__main__':
    sys.exit(main())
