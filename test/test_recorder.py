# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The recorder's cut at the last landing, with messages delivered out of order across topics.

Each topic is delivered on its own, so a command sent after the last end event can reach the
recorder before that event does. The recorder is fed such an order directly (no other process)
and the file it writes is read back with the MCAP readers.
"""

import json
import random

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402, I100 -- after importorskip
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from ua2mdc_ros.logs.recording import read_flight  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def recorder(tmp_path, monkeypatch):
    # unseeded on purpose: two suites on one host must not share a domain
    monkeypatch.setenv('ROS_DOMAIN_ID', str(random.randint(100, 200)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(args=['--ros-args', '-p', f'output:={tmp_path / "flight.mcap"}',
                     '-p', 'episodes:=2'])
    from ua2mdc_ros.nodes.recorder_node import RecorderNode
    node = RecorderNode()
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def test_what_was_sent_after_the_last_landing_is_dropped_even_when_it_came_first(recorder,
                                                                                 tmp_path):
    episode = recorder.make_callback('/lander/episode', 'std_msgs/msg/String')
    command = recorder.make_callback('/lander/command', 'std_msgs/msg/Float32MultiArray')

    def end(number, sent):
        message = String(data=json.dumps({'event': 'end', 'episode': number}))
        episode(serialize_message(message), {'source_timestamp': sent})

    def send(value, sent):
        command(serialize_message(Float32MultiArray(data=[value])), {'source_timestamp': sent})

    send(0.5, 5)     # landing 1
    end(1, 10)
    send(1.0, 15)    # landing 2
    send(9.0, 30)    # the next landing's, received before landing 2's end
    end(2, 20)
    send(8.0, 25)    # the next landing's, received after
    send(2.0, 18)    # landing 2's, delivered late
    assert recorder.landed_all_at is not None   # the last landing is in: it drains now
    # /diagnostics shows the cut: 2 landings, 5 of the 7 messages written, 2 not recorded
    level, message, values = recorder.status()
    assert level == 'OK' and 'landing 2 recorded' in message
    assert values['landings'] == 2 and values['messages_written'] == 5
    assert values['sent_after_last_landing_not_recorded'] == 2
    assert values['messages_held'] == 0 and values['callback_errors'] == 0
    recorder.close()

    records = list(read_flight(tmp_path / 'flight.mcap'))
    commands = [r.message.data[0] for r in records if r.topic == '/lander/command']
    ends = [json.loads(r.message.data)['episode'] for r in records if r.topic == '/lander/episode']
    assert commands == [0.5, 1.0, 2.0] and ends == [1, 2]
    assert recorder.after_last_landing == 2
    assert [r.time_ns for r in records] == sorted(r.time_ns for r in records)


def test_a_recording_stopped_before_its_last_landing_keeps_all_it_received(recorder, tmp_path):
    command = recorder.make_callback('/lander/command', 'std_msgs/msg/Float32MultiArray')
    for k, value in enumerate((1.0, 2.0, 3.0)):   # landing 1 of 2, then Ctrl-C
        command(serialize_message(Float32MultiArray(data=[value])), {'source_timestamp': k})
    level, message, values = recorder.status()
    assert level == 'OK' and message.startswith('recording to')
    assert values['landings'] == 0 and values['messages_written'] == 3
    recorder.close()
    records = list(read_flight(tmp_path / 'flight.mcap'))
    assert [r.message.data[0] for r in records] == [1.0, 2.0, 3.0]
