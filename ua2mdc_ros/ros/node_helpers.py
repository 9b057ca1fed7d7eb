# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Small rclpy helpers shared by the nodes.

QoS, callbacks that nothing can kill, diagnostics and main(); parameters: parameters.py.
"""

import gc
import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import Optional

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
#   trainer's ROS thread takes in (bench/RESULTS.md, section 4c).
TRANSITION_QOS = qos(depth=10000)
# events: rare and each one counts (outcomes, statistics).
EVENT_QOS = qos(depth=100)
# conditions and weights: state, not a stream; transient-local hands a late joiner the latest.
LATCHED_QOS = qos(depth=1, latched=True)
# a policy's weights reader: latched, and deep enough that forged messages arriving in a flood
#   cannot push a genuine one out before the policy reads it (it drains the queue at each
#   callback: take_waiting). Its depth bounds what a flood can make it hold.
WEIGHTS_READER_QOS = qos(depth=32, latched=True)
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

    def __call__(self, name: str, callback, with_info: bool = False):
        """
        Return the guarded callback (with_info: it takes the message and its MessageInfo).

        rclpy passes the message info only to a callback of two parameters.
        """
        if with_info:
            inner = self(name, callback)
            return lambda message, info: inner(message, info)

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


class StopSignals:
    """
    SIGINT and SIGTERM as ROS 2 nodes should take them: the first asks the node to stop.

    The node then finishes what it does (the trainer writes its checkpoint) with its context
    still valid, so its last log lines and messages go out, and exits 0. A second signal
    (a terminal's Ctrl-C reaches both launch and the node) is noted in one line and changes
    nothing: what is being written is never cut short. Once the node is gone, the process
    ignores them while it exits (ignore_from_now_on).
    """

    def __init__(self, name: str):
        self.name = name
        self.received: Optional[int] = None
        self.repeated = 0
        self.install()

    def install(self) -> None:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self.on_signal)

    def ignore_from_now_on(self) -> None:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)

    def on_signal(self, signum, frame) -> None:
        if self.received is None:
            self.received = signum
            return
        self.repeated += 1
        if self.repeated == 1:
            print(f'{self.name}: stopping already; finishing first (signal '
                  f'{signal.Signals(signum).name} noted)', file=sys.stderr, flush=True)


FASTDDS_PROFILE = Path(__file__).with_name('fastdds_memory.xml')
FASTDDS_SETTINGS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                    'RMW_FASTRTPS_USE_QOS_FROM_XML')


def bound_middleware_memory() -> bool:
    """
    Have Fast DDS give back a message's memory once it is read; -> whether these settings apply.

    Without this, rmw_fastrtps keeps each reader's sample buffers at the largest message it ever
    held: one 100 MB message from any peer left a policy node 96 MB larger for good. With the
    dynamic memory of FASTDDS_PROFILE, RSS was back within 1 MB after it (issue 44.8).
    rmw_fastrtps reads Fast DDS's memory settings from XML only under
    RMW_FASTRTPS_USE_QOS_FROM_XML, which still honours every QoS set in code. Set before
    rclpy.init, where the middleware reads them. Another RMW, or a user's own Fast DDS settings
    (any of FASTDDS_SETTINGS in the environment), are left as they are.
    """
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') not in (
            'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'):
        return False
    if any(name in os.environ for name in FASTDDS_SETTINGS):
        return False
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
    os.environ['RMW_FASTRTPS_USE_QOS_FROM_XML'] = '1'
    return True


def node_executor(node, stop: StopSignals, events: bool):
    """
    Return the executor a node of ours spins in.

    events: rclpy's EventsExecutor (rclpy.experimental, in C++), for the two nodes on the path
    of every step, sim_bridge and policy_node. rclpy's SingleThreadedExecutor builds its wait
    set again, in Python, at every wake-up, which is where a lock-step flight through ROS spent
    most of its time (bench/experiments/records/16_lockstep_flight.md); the EventsExecutor is
    called as each message arrives (record 17_events_executor). Experimental, it is left to
    those two: it serves no guard condition (trainer_node wakes on one when its learner has
    news), and the recorder's subscriptions once ended it in a SystemError. Some of its versions
    install their own SIGINT and SIGTERM handlers (the one of the Jazzy wheels does not): ours
    are put back over them, so that a stop still lets the node finish with its ROS context
    valid. An rclpy without it gives the SingleThreadedExecutor.
    """
    from rclpy.executors import SingleThreadedExecutor
    if not events:
        return SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        node.get_logger().info('this rclpy has no EventsExecutor: spinning in the '
                               'SingleThreadedExecutor (lock-step flights are slower)')
        return SingleThreadedExecutor()
    executor = EventsExecutor()
    stop.install()
    return executor


def run_node(args, make_node, done=None, on_exit=None, deliver_s: float = 0.0,
             events_executor: bool = False) -> int:
    """
    Run a node as main(): init, spin until done(node) or a stop signal, on_exit(node), clean up.

    SIGINT or SIGTERM stops the node (StopSignals): on_exit runs with the ROS context still
    valid, then the node is destroyed and the process exits 0. A mistake in the node's set-up
    (a parameter, a checkpoint or key file: ValueError or OSError while it is built) ends it
    with one line naming the problem and exit code 2. deliver_s, once done, waits that long at
    most for readers to acknowledge the last messages (wait_until_delivered), and says so if
    some never did. events_executor: spin in rclpy's EventsExecutor (node_executor).
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    name = Path(sys.argv[0]).name
    # our own handlers, installed before init: rclpy's would invalidate the context at once,
    # and the handlers rclpy saves at init (and puts back at shutdown) are then ours
    stop = StopSignals(name)
    bound_middleware_memory()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as error:  # rcl's own parse errors: a malformed --ros-args
        print(f'{name}: cannot start: {str(error).splitlines()[0]} (check the --ros-args)',
              file=sys.stderr)
        return 2
    node = executor = None
    try:
        try:
            node = make_node()
        except (ValueError, OSError, ParameterException, SystemExit) as error:
            if isinstance(error, SystemExit) and not isinstance(error.code, str):
                raise
            text = error.code if isinstance(error, SystemExit) else str(error)
            prefix = f'{name}: '
            print(text if text.startswith(prefix) else prefix + text, file=sys.stderr)
            return 2
        # one executor for the node's life: rclpy.spin_once(node) adds and removes the node,
        # rebuilding the wait set, at every wake-up
        executor = node_executor(node, stop, events_executor)
        executor.add_node(node)
        while rclpy.ok() and stop.received is None and not (done and done(node)):
            executor.spin_once(timeout_sec=0.1)
        if deliver_s > 0 and rclpy.ok() and stop.received is None:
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
        # the context was shut down from outside while a callback was publishing: a stop
    finally:
        if node is not None:
            if on_exit:
                on_exit(node)
            if executor is not None:
                executor.shutdown(timeout_sec=0)   # no callback runs any more
                # an EventsExecutor that handled signals puts SIG_DFL back when it goes: ours again
                executor = None
                stop.install()
            node.destroy_node()
        rclpy.try_shutdown()
        # the node has stopped; what is left is the interpreter's own exit, which can take a
        # second (freeing torch). A signal then (launch's SIGTERM after a slow stop) must not
        # turn exit 0 into death by signal: Python's exit puts SIG_DFL back for every signal
        # with a Python handler, so the stop signals are ignored from here, which it keeps
        stop.ignore_from_now_on()
        # and the exit's last full garbage collection walks every object torch created (1-3 s
        # measured with py-spy): frozen objects are left out of it and freed as usual
        gc.freeze()
    return 0


def read_message(data: bytes, msg_type, max_bytes: Optional[int] = None):
    """
    Deserialise a raw sample, or InterfaceError: malformed CDR is a refused message.

    rclpy raises a RuntimeError (RMWError) on bytes that are not a `msg_type`; a raw
    subscription's callback would end in a callback error for what is only a bad message. A
    sample over max_bytes is refused unread: deserialising it would cost its size again.
    """
    from rclpy.serialization import deserialize_message
    from ua2mdc_ros.wire.interface import InterfaceError
    if max_bytes is not None and len(data) > max_bytes:
        raise InterfaceError(f'{msg_type.__name__} message of {len(data):,} bytes, over the '
                             f'{max_bytes:,} it may have: refused unread')
    try:
        return deserialize_message(data, msg_type)
    except RuntimeError:
        raise InterfaceError(f'malformed {msg_type.__name__} message ({len(data):,} bytes that '
                             'do not deserialise), refused') from None


TRIM_AFTER_BYTES = 256 * 1024   # a refused message this large: give the heap back


class LogThrottle:
    """
    Rate limits for log lines that a flood can reach thousands of times a second.

    rclpy's own throttle_duration_sec captures the caller's frame and builds the log record
    before it throttles: 0.4 ms a call (measured), which held a policy node to about 1.5k forged
    weights messages a second, the rest lost unread. This decides first, in well under a
    microsecond; what is refused is counted on /diagnostics either way.

        if self.throttle.due('bad observation', 2.0):
            self.get_logger().warn(f'bad observation: {error}')
    """

    def __init__(self):
        self.last = {}

    def due(self, line: str, seconds: float) -> bool:
        """Whether `line` may be logged now (at most once every `seconds`)."""
        now = time.monotonic()
        if now - self.last.get(line, -math.inf) < seconds:
            return False
        self.last[line] = now
        return True


class MemoryGiveBack:
    """
    Hand the C heap's free memory back to the system after a large message (glibc only).

    A refused 4 MB observation is freed at once, yet glibc keeps the freed heap for reuse:
    five of them left a policy node 15-19 MB larger for good (three runs); malloc_trim(0) gave
    it back (within 2 MB of before). Called when due() from a node's 1 Hz timer: trimming walks
    the heap, so it runs at most once a second and only after a large refused message.
    """

    def __init__(self):
        import ctypes
        import ctypes.util
        self.pending = False
        try:
            libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
            self.malloc_trim = libc.malloc_trim
        except (OSError, AttributeError):   # not glibc: nothing to trim
            self.malloc_trim = None

    def note_refused(self, size: int) -> None:
        """Note a refused message of `size` bytes: a large one leaves the heap grown."""
        if size > TRIM_AFTER_BYTES:
            self.pending = True

    def due(self) -> None:
        if self.pending and self.malloc_trim is not None:
            self.malloc_trim(0)
        self.pending = False


def take_waiting(subscription, limit: int):
    """
    Yield up to `limit` more samples already queued on a subscription, one at a time.

    The executor takes one sample per subscription per wake-up, about 4k a second here: a
    flood faster than that keeps a keep-last queue full, and a genuine sample in it is pushed
    out before its turn. Draining the queue in the callback reads every sample (25k of 25k at
    5k a second, measured, against 19-24k taken by the executor alone). rclpy's executor takes
    samples the same way (Subscription.handle.take_message).
    """
    with subscription.handle:
        for _ in range(limit):
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if taken is None:
                return
            yield taken[0]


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

    level is 'OK', 'WARN' or 'ERROR'. A WatchedNode's (ua2mdc_ros.ros.endpoints) also holds the
    status of its endpoints.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    if hasattr(node, 'endpoint_status'):
        statuses = [*statuses, node.endpoint_status()]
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
