# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Monitor.

An operator's view. Each landing's outcome with the uncertainty the policy felt during it, and a
summary after `episodes` landings (0: run until Ctrl-C), or sooner when the vehicle says it has
stopped (its `stop` event: no more landings will come). A vehicle whose last training episode
awaits its trainer's word (its end event says `last`) may fly a validation after it: the
monitor then ends at its stop.

Subscribes: <vehicle>/uncertainty and <vehicle>/episode.
"""

import sys

from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, String
from ua2mdc_ros.logs.landing_log import decision_values, LandingLog
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, EVENT_QOS, LogThrottle, run_node,
                                         TELEMETRY_QOS)
from ua2mdc_ros.ros.parameters import declare_parameters, Parameter, ParameterGuard
from ua2mdc_ros.ros.ros_messages import from_multiarray
from ua2mdc_ros.wire.interface import (decode_segments, InterfaceError, parse_episode_event,
                                       UNCERTAINTY_LABELS)


PARAMETERS = (
    Parameter('episodes', 0, 'stop after this many landings with a summary (0: never)', 0,
              1_000_000),
)


class MonitorNode(Node):
    def __init__(self):
        super().__init__('monitor', namespace='lander')
        self.expected = declare_parameters(self, PARAMETERS).episodes
        self.parameter_guard = ParameterGuard(self, PARAMETERS)
        guard = CallbackGuard(self.get_logger())
        self.throttle = LogThrottle()
        self.create_subscription(Float32MultiArray, 'uncertainty',
                                 guard('uncertainty', self.on_uncertainty), TELEMETRY_QOS)
        self.create_subscription(String, 'episode', guard('episode', self.on_episode), EVENT_QOS)
        self.log = LandingLog()
        self.done = False

    def on_uncertainty(self, msg: Float32MultiArray) -> None:
        try:
            values = decode_segments(*from_multiarray(msg), UNCERTAINTY_LABELS)
        except InterfaceError as error:
            if self.throttle.due('bad uncertainty message', 5.0):
                self.get_logger().warn(f'bad uncertainty message: {error}')
            return
        self.log.on_uncertainty(decision_values(values), self.seconds_now())

    def seconds_now(self) -> float:
        return self.get_clock().now().nanoseconds / 1e9   # simulated time under use_sim_time

    def on_episode(self, msg: String) -> None:
        try:
            event = parse_episode_event(msg.data)
        except InterfaceError as error:
            if self.throttle.due('bad episode event', 5.0):
                self.get_logger().warn(str(error))
            return
        if event.get('event') == 'stop' and self.expected and not self.done:
            self.on_vehicle_stopped(event)
            return
        line = self.log.on_episode(event, self.seconds_now())
        if line is None:
            return
        self.get_logger().info(line)
        if self.expected and len(self.log.landings) >= self.expected and not self.done and \
                'validation' not in event:
            if event.get('last') is True:   # a validation may follow it: end at the stop
                self.get_logger().info('its last training episode: waiting for the vehicle to '
                                       'stop (its trainer may ask for a validation first)')
                return
            self.get_logger().info(self.log.summary_line())
            self.done = True

    def on_vehicle_stopped(self, event: dict) -> None:
        """
        Stop: the vehicle has flown all its episodes, no more landings will come.

        Says how many landings this monitor saw, so a landing missed (a monitor started late)
        is not a silent gap in the summary.
        """
        seen = len(self.log.landings)
        if seen < self.expected:
            self.get_logger().info(
                f'the vehicle stopped ({event.get("reason", "no reason given")}) after this '
                f'monitor saw {seen} of the {self.expected} landings it waited for')
        if seen:
            self.get_logger().info(self.log.summary_line())
        self.done = True


def main(args=None) -> int:
    def summarise_if_stopped(node):
        if not node.done and node.log.landings:   # Ctrl-C before the last landing
            node.get_logger().info(node.log.summary_line())
    return run_node(args, MonitorNode, done=lambda node: node.done,
                    on_exit=summarise_if_stopped)


if __name__ == '__main__':
    sys.exit(main())
