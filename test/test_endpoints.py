# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
WatchedNode: no per-endpoint event handlers, and what they said is said from the graph.

And the executor our nodes spin in (node_helpers.node_executor): a stop signal stays ours.
"""

import os
import random
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402, I100 -- after importorskip
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from ua2mdc_ros.ros.endpoints import UNMATCHED_GRACE_S, WatchedNode  # noqa: E402
from ua2mdc_ros.ros.node_helpers import diagnostic_array, qos  # noqa: E402


STRING_WRITER = """
import time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('string_writer')
node.create_publisher(String, '/typed_in', 1)
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


@pytest.fixture
def context():
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init()
    nodes = []
    yield nodes
    for node in nodes:
        if isinstance(node, subprocess.Popen):
            node.kill()
            node.wait()
        else:
            node.destroy_node()
    rclpy.try_shutdown()


def spin_until(nodes, condition, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for node in nodes:
            rclpy.spin_once(node, timeout_sec=0.02)
        if condition():
            return True
    return False


def test_a_watched_node_adds_no_waitables_where_rclpy_adds_two_per_endpoint(context):
    plain = rclpy.create_node('plain')
    watched = WatchedNode('watched')
    context.extend([plain, watched])
    for node in (plain, watched):
        node.create_publisher(String, 'out', qos(depth=1))
        node.create_subscription(String, 'in', lambda msg: None, qos(depth=1))
    # rclpy's defaults: incompatible QoS and incompatible type for each endpoint (its own
    # parameter-events publisher included)
    endpoints = len(list(plain.publishers)) + len(list(plain.subscriptions))
    assert endpoints == 3 and len(list(plain.waitables)) == 2 * endpoints
    assert list(watched.waitables) == []


def test_an_endpoint_that_never_matches_is_warned_once_and_shown_in_diagnostics(context):
    watched = WatchedNode('watched')
    other = rclpy.create_node('other')
    context.extend([watched, other])
    logged = []
    watched.get_logger().warn = logged.append
    watched.create_subscription(Float32MultiArray, '/reliable_in', lambda msg: None,
                                qos(depth=1))
    watched.create_subscription(Float32MultiArray, '/typed_in', lambda msg: None, qos(depth=1))
    watched.create_subscription(Float32MultiArray, '/fine_in', lambda msg: None, qos(depth=1))
    # a best-effort writer cannot serve a reliable reader; a String writer (another process:
    # one process cannot hold two types on a topic) is another type
    other.create_publisher(Float32MultiArray, '/reliable_in',
                           QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    typed = subprocess.Popen([sys.executable, '-c', STRING_WRITER])
    context.append(typed)
    fine = other.create_publisher(Float32MultiArray, '/fine_in', qos(depth=1))
    assert spin_until([watched, other], lambda: all(
        watched.count_publishers(t) == 1 for t in ('/reliable_in', '/typed_in', '/fine_in'))
        and fine.get_subscription_count() == 1)
    start = time.monotonic()
    assert watched.unmatched_endpoint_topics(now=start) == []    # within the grace: discovery
    later = start + UNMATCHED_GRACE_S
    assert watched.unmatched_endpoint_topics(now=later) == ['/reliable_in', '/typed_in']
    watched.unmatched_since = {t: since - UNMATCHED_GRACE_S
                               for t, since in watched.unmatched_since.items()}
    array = diagnostic_array(watched, [('ua2mdc: main', 'OK', 'fine', {})])
    status = {s.name: s for s in array.status}['ua2mdc: watched endpoints']
    assert status.level == DiagnosticStatus.WARN and '/reliable_in' in status.message
    assert {kv.key: kv.value for kv in status.values} == {'unmatched_topics': '2'}
    diagnostic_array(watched, [])                              # said once per topic
    assert len(logged) == 2 and all('has not matched ours' in line for line in logged)


EXECUTOR_CHECK = """
import os, signal, sys
import rclpy
from rclpy.signals import SignalHandlerOptions
from ua2mdc_ros.ros.node_helpers import node_executor, StopSignals
if sys.argv[1] == 'no_events_executor':
    sys.modules['rclpy.experimental'] = None      # an rclpy without it
stop = StopSignals('check')
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node('executor_check')
executor = node_executor(node, stop, events=True)
executor.add_node(node)
print(type(executor).__name__, signal.getsignal(signal.SIGINT) == stop.on_signal)
os.kill(os.getpid(), signal.SIGINT)
executor.spin_once(timeout_sec=0.1)
print(stop.received == signal.SIGINT, rclpy.ok())
"""


@pytest.mark.parametrize('case', ['events_executor', 'no_events_executor'])
def test_a_stop_signal_stays_ours_in_the_executor_a_node_spins_in(case):
    """SIGINT reaches our StopSignals, whatever the executor, and the context stays valid."""
    done = subprocess.run([sys.executable, '-c', EXECUTOR_CHECK, case], capture_output=True,
                          text=True, timeout=60, env=dict(
                              os.environ, ROS_DOMAIN_ID=str(random.randint(100, 200)),
                              ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    kind = 'EventsExecutor' if case == 'events_executor' else 'SingleThreadedExecutor'
    assert done.returncode == 0 and done.stdout.split() == [kind, 'True', 'True', 'True'], \
        done.stdout + done.stderr
