# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Nodes without QoS event handlers on their endpoints: the graph is watched instead.

rclpy gives every publisher and subscription two event handlers by default (incompatible QoS,
incompatible type). Each is a waitable that the executor puts into its wait set again at every
wake-up: in a node of ours one `spin_once` cost 331 us with them and 149 us without (a second
quiet run: 580 and 210 us; bench/experiments/records/16_lockstep_flight.md). A lock-step step wakes
the bridge and the policy at least once each, so that cost is paid on every step.

What those handlers said, an endpoint on the graph that never matched ours (a QoS it cannot
match, or another message type on the topic), `WatchedNode` says from the graph once a second,
with the node's diagnostics: a WARN line per topic, and a status of its own in /diagnostics.
"""

import time
from typing import Dict, List, Optional

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

# discovery lists a new endpoint a moment before it matches ours
UNMATCHED_GRACE_S = 5.0


class WatchedNode(Node):
    """A Node without per-endpoint event handlers, whose `endpoint_status` watches the graph."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.unmatched_since: Dict[str, float] = {}   # topic -> first seen unmatched
        self.unmatched_said = set()

    def create_publisher(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks',
                          SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(*args, **kwargs)

    def unmatched_endpoint_topics(self, now: Optional[float] = None) -> List[str]:
        """Topics where an endpoint on the graph has not matched ours for UNMATCHED_GRACE_S."""
        now = time.monotonic() if now is None else now
        unmatched = {pub.topic_name for pub in self.publishers
                     if self.count_subscribers(pub.topic_name) > pub.get_subscription_count()}
        unmatched |= {sub.topic_name for sub in self.subscriptions
                      if self.count_publishers(sub.topic_name) > sub.get_publisher_count()}
        self.unmatched_since = {topic: self.unmatched_since.get(topic, now)
                                for topic in unmatched}
        self.unmatched_said &= unmatched    # matched again: say it again if it recurs
        return sorted(topic for topic, since in self.unmatched_since.items()
                      if now - since >= UNMATCHED_GRACE_S)

    def endpoint_status(self) -> tuple:
        """-> (name, level, message, values) of a diagnostics status; WARN lines once per topic."""
        topics = self.unmatched_endpoint_topics()
        for topic in set(topics) - self.unmatched_said:
            self.unmatched_said.add(topic)
            self.get_logger().warn(
                f'an endpoint on {topic} has not matched ours for {UNMATCHED_GRACE_S:g} s: '
                'its QoS (reliability, durability) or its message type differs, and no message '
                'passes between the two')
        message = ('unmatched endpoints on ' + ', '.join(topics)) if topics else \
            'every endpoint on our topics matched'
        return (f'ua2mdc: {self.get_name()} endpoints', 'WARN' if topics else 'OK', message,
                {'unmatched_topics': len(topics)})
