"""monitor: an operator's view. Each landing's outcome with the uncertainty the policy felt
during it, and a summary after `episodes` landings (0: run until Ctrl-C).

Subscribes: /ua2mdc/uncertainty and <vehicle>/episode.
"""

import sys

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, String

from ua2mdc_ros.interface import (UNCERTAINTY_LABELS, InterfaceError, decode_segments,
                                  parse_episode_event)
from ua2mdc_ros.node_helpers import EVENT_QOS, TELEMETRY_QOS, declare, run_node
from ua2mdc_ros.ros_messages import from_multiarray

SHOWN = ('cvar_mean', 'epistemic_std', 'aleatoric_spread')


class MonitorNode(Node):
    def __init__(self):
        super().__init__('monitor', namespace='lander')
        self.expected = declare(self, 'episodes', 0, 'stop after this many landings (0: never)',
                                0, 1_000_000, read_only=True)
        self.create_subscription(Float32MultiArray, '/ua2mdc/uncertainty', self.on_uncertainty,
                                 TELEMETRY_QOS)
        self.create_subscription(String, 'episode', self.on_episode, EVENT_QOS)
        self.current = {k: [] for k in SHOWN}
        self.finished_episodes = []
        self.done = False

    def on_uncertainty(self, msg: Float32MultiArray) -> None:
        try:
            values = decode_segments(*from_multiarray(msg), UNCERTAINTY_LABELS)
        except InterfaceError as error:
            self.get_logger().warn(f'bad uncertainty message: {error}', throttle_duration_sec=5.0)
            return
        for key in SHOWN:
            self.current[key].append(float(values[key][0]))

    def on_episode(self, msg: String) -> None:
        try:
            event = parse_episode_event(msg.data)
        except InterfaceError as error:
            self.get_logger().warn(str(error), throttle_duration_sec=5.0)
            return
        if event['event'] == 'start':
            self.current = {k: [] for k in SHOWN}
            return
        means = {k: float(np.mean(v)) if v else float('nan') for k, v in self.current.items()}
        self.finished_episodes.append({**event, **means})
        self.get_logger().info(
            f"landing {event['episode']}: {event['outcome'].upper()}"
            f"{' (success)' if event['success'] else ''}, return {event['return']:.1f}, "
            f"{event['steps']} steps, wind {event['wind_power']:.1f}, turbulence "
            f"{event['turbulence_power']:.2f} | mean CVaR {means['cvar_mean']:.1f}, epistemic "
            f"{means['epistemic_std']:.2f}, aleatoric {means['aleatoric_spread']:.2f}")
        if self.expected and len(self.finished_episodes) >= self.expected:
            self.summarise()
            self.done = True

    def summarise(self) -> None:
        e = self.finished_episodes
        n = len(e)
        count = {o: sum(x['outcome'] == o for x in e) for o in ('landed', 'crashed', 'timed_out')}
        self.get_logger().info(
            f"summary of {n} landings: {sum(x['success'] for x in e)} successes, "
            f"{count['landed']} landed, {count['crashed']} crashed, {count['timed_out']} timed "
            f"out; mean return {np.mean([x['return'] for x in e]):.1f}; mean epistemic spread "
            f"{np.nanmean([x['epistemic_std'] for x in e]):.2f}, mean aleatoric spread "
            f"{np.nanmean([x['aleatoric_spread'] for x in e]):.2f}, mean CVaR "
            f"{np.nanmean([x['cvar_mean'] for x in e]):.1f}")


def main(args=None) -> int:
    def summarise_if_stopped(node):
        if not node.done and node.finished_episodes:
            node.summarise()
    return run_node(args, MonitorNode, done=lambda node: node.done,
                    on_exit=summarise_if_stopped)


if __name__ == '__main__':
    sys.exit(main())
