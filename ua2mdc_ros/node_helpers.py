# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Small rclpy helpers shared by the nodes.

QoS, callbacks that nothing can kill, diagnostics and main(); parameters: parameters.py.
"""

import sys
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def qos(depth: int, reliable: bool = True, latched: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


# Named QoS per topic, and why:
# control: the newest observation / command is all that matters; reliable so no lock-step
#   step is silently lost.
CONTROL_QOS = qos(depth=1)
# transitions: every one is training data; a deep queue absorbs bursts beyond what the
#   trainer's ROS thread takes beside its learner thread (bench/RESULTS.md, section 4c).
TRANSITION_QOS = qos(depth=10000)
# events: rare and each one counts (outcomes, statistics).
EVENT_QOS = qos(depth=100)
# conditions and weights: state, not a stream; transient-local hands a late joiner the latest.
LATCHED_QOS = qos(depth=1, latched=True)
# telemetry (uncertainty, odometry, diagnostics): reliable so default-QoS tools
#   (ros2 topic echo, rqt, PlotJuggler) receive it; shallow so a slow reader never backs it up.
TELEMETRY_QOS = qos(depth=10)


class CallbackGuard:
    """
    Wraps a node's callbacks so that nothing they receive ends the node.

    An exception the callback did not handle is logged (at most every 5 s per callback), counted,
    and makes the node's diagnostics ERROR for hold_s seconds; the node goes on with the next
    message.
    """

    def __init__(self, logger, hold_s: float = 10.0):
        self.logger = logger
        self.hold_s = hold_s
        self.counts = {}
        self.total = 0
        self.last = None          # (time, callback name, error text)

    def __call__(self, name: str, callback):
        def guarded(*args):
            try:
                return callback(*args)
            except Exception as error:  # noqa: B902 -- the point: nothing ends the node
                import rclpy
                if not rclpy.ok():
                    return  # shutting down (Ctrl-C): publishers are gone, not an error
                self.total += 1
                self.counts[name] = self.counts.get(name, 0) + 1
                text = f'{type(error).__name__}: {str(error)[:200]}'
                self.last = (time.monotonic(), name, text)
                self.logger.error(f'{name} callback failed ({self.counts[name]} so far), '
                                  f'going on: {text}', throttle_duration_sec=5.0)
        return guarded

    def worst(self, level: str, message: str, now: float):
        """Return the (level, message), raised to ERROR while a callback failure is recent."""
        if self.last is not None and now - self.last[0] <= self.hold_s:
            return 'ERROR', f'{self.last[1]} callback failed: {self.last[2]}'
        return level, message


def wait_until_delivered(node, timeout_s: float) -> int:
    """
    Wait up to timeout_s for the readers of each reliable publisher to acknowledge its messages.

    A node that stops just after its last publish would otherwise take with it what a busy
    reader had not yet received: a lost sample is resent only at the writer's next heartbeat,
    which can come after the process is gone. Returns how many publishers were left
    unacknowledged.
    """
    from rclpy.duration import Duration
    end = time.monotonic() + timeout_s
    unacknowledged = 0
    for publisher in node.publishers:
        if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
            left = max(0.0, end - time.monotonic())
            unacknowledged += not publisher.wait_for_all_acked(Duration(seconds=left))
    return unacknowledged


def run_node(args, make_node, done=None, on_exit=None, deliver_s: float = 0.0) -> int:
    """
    Run a node as main(): init, spin until done(node) or Ctrl-C, on_exit(node), clean up.

    A mistake in the node's set-up (a parameter, a checkpoint or key file: ValueError or
    OSError while it is built) ends it with one line naming the problem and exit code 2.
    deliver_s, once done, waits that long at most for readers to acknowledge the last
    messages (wait_until_delivered), and says so if some never did.
    """
    from pathlib import Path

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    try:
        rclpy.init(args=args)
    except Exception as error:  # rcl's own parse errors: a malformed --ros-args
        print(f'{Path(sys.argv[0]).name}: cannot start: {str(error).splitlines()[0]} '
              '(check the --ros-args)', file=sys.stderr)
        return 2
    node = None
    try:
        try:
            node = make_node()
        except (ValueError, OSError, ParameterException, SystemExit) as error:
            if isinstance(error, SystemExit) and not isinstance(error.code, str):
                raise
            text = error.code if isinstance(error, SystemExit) else str(error)
            prefix = f'{Path(sys.argv[0]).name}: '
            print(text if text.startswith(prefix) else prefix + text, file=sys.stderr)
            return 2
        while rclpy.ok() and not (done and done(node)):
            rclpy.spin_once(node, timeout_sec=0.1)
        if deliver_s > 0 and rclpy.ok():
            unacknowledged = wait_until_delivered(node, deliver_s)
            if unacknowledged:
                node.get_logger().warning(
                    f'{unacknowledged} publishers still had unacknowledged messages after '
                    f'{deliver_s:g} s: a reader may have missed the last of them')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C shut the context down while a callback was publishing: a normal stop
    finally:
        if node is not None:
            if on_exit:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def telemetry_float(value) -> float:
    """Return a statistic as a float for a message: NaN for what is not a float-sized number."""
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return float('nan')
    return number


def diagnostic_array(node, statuses):
    """
    Return a stamped DiagnosticArray of statuses [(name, level, message, values)].

    level is 'OK', 'WARN' or 'ERROR'.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    levels = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
              'ERROR': DiagnosticStatus.ERROR}
    array = DiagnosticArray(status=[
        DiagnosticStatus(
            level=levels[level], name=name, message=message, hardware_id=node.get_namespace(),
            values=[KeyValue(key=k, value=f'{v:.6g}' if isinstance(v, float) else str(v))
                    for k, v in values.items()])
        for name, level, message, values in statuses])
    array.header.stamp = node.get_clock().now().to_msg()
    return array
