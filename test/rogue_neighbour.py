# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A hostile or clumsy participant on the same ROS domain (run by test_ros_nodes.py).

Publishes at the lander and the learner, for `seconds`: forged, unsigned, wrongly signed,
replayed, oversized and malformed weights; non-finite, huge and misshapen observations,
commands and transitions; episode events that once killed nodes. Prints what it sent as JSON.

    python test/rogue_neighbour.py SECONDS
    python test/rogue_neighbour.py --forged-weights RATE SECONDS   # a flood of forged weights
"""

import json
import sys
import time

import numpy as np
from policies.files.checkpoint import checkpoint_dict, make_agent, to_bytes
import rclpy
from std_msgs.msg import Float32MultiArray, String, UInt8MultiArray
from ua2mdc_ros.ros.node_helpers import CONTROL_QOS, EVENT_QOS, LATCHED_QOS, TRANSITION_QOS
from ua2mdc_ros.ros.ros_messages import to_float32_multiarray, to_uint8_multiarray
from ua2mdc_ros.wire.interface import encode_segments, encode_transition
from ua2mdc_ros.wire.weights_auth import sign_weights, WeightsVersion


def forged_weights(replay):
    """Weights messages no policy may adopt (the replay: a real one, sent again later)."""
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1])
    body = to_bytes(checkpoint_dict(agent, {'weights_version': 10**12}))
    wrong_key = b'\x66' * 32
    messages = [
        ([('sha256', 32), ('checkpoint', len(body))], bytes(32) + body),      # old, unsigned
        sign_weights(wrong_key, WeightsVersion(2**62, 10**12), 0, body),       # wrong key
        ([('hmac', 32), ('header', 8), ('checkpoint', 4)], b'\x00' * 44),      # malformed
        ([('hmac', 32), ('header', 10**6), ('checkpoint', 1)], b'\x00' * 40),  # lying sizes
        ([('hmac', 32), ('header', 2), ('checkpoint', 5_000_000)],
         b'\x01' * 5_000_034),                                                  # oversized
    ]
    if replay is not None:
        messages.append(replay)
    return messages


def flood_forged_weights(rate: float, seconds: float) -> int:
    """
    Send forged weights at `rate` a second for `seconds`; print 'flooding', then what was sent.

    A random signature over a header that claims newer weights, a 1 kB body: the cheapest
    forgery to send, so the flood is as fast as a peer can make it.
    """
    rclpy.init()
    node = rclpy.create_node('forger')
    pub = node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS)
    end = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    rng = np.random.default_rng(0)
    header = json.dumps({'run': 1, 'counter': 10**9, 'updates': 10**9,
                         'body_sha256': '0' * 64}).encode()
    body = bytes(1024)
    layout = [('hmac', 32), ('header', len(header)), ('checkpoint', len(body))]
    messages = [to_uint8_multiarray(layout, rng.bytes(32) + header + body) for _ in range(64)]
    started, sent = time.perf_counter(), 0
    print('flooding', flush=True)
    while (now := time.perf_counter()) - started < seconds:
        due = int((now - started) * rate)
        while sent < due:
            pub.publish(messages[sent % len(messages)])
            sent += 1
        time.sleep(0.0002)
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({'sent': sent, 'seconds': time.perf_counter() - started}), flush=True)
    return 0


def main() -> int:
    if sys.argv[1] == '--forged-weights':
        return flood_forged_weights(float(sys.argv[2]), float(sys.argv[3]))
    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('rogue_neighbour')
    pubs = {
        'weights': node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS),
        'observation': node.create_publisher(Float32MultiArray, '/lander/observation',
                                             CONTROL_QOS),
        'command': node.create_publisher(Float32MultiArray, '/lander/command', CONTROL_QOS),
        'transition': node.create_publisher(Float32MultiArray, '/lander/transition',
                                            TRANSITION_QOS),
        'episode': node.create_publisher(String, '/lander/episode', EVENT_QOS),
    }
    first_real = []
    node.create_subscription(UInt8MultiArray, '/ua2mdc/weights',
                             lambda m: first_real.append(m) if not first_real else None,
                             LATCHED_QOS)
    sent = dict.fromkeys(pubs, 0)

    def array(label, values):
        return to_float32_multiarray(*encode_segments([(label, values)]))
    bad_observations = [array('observation', np.full(8, np.nan)),
                        array('observation', np.full(8, 1e38, np.float32)),
                        array('observation', np.zeros(3)), array('speed', np.zeros(8)),
                        array('observation', np.zeros(100_000))]
    bad_commands = [array('command', [np.nan, 0.0]), array('command', [5.0, -7.0]),
                    array('command', [0.0]), array('command', np.zeros(10_000))]
    zero = np.zeros(8, np.float32)
    bad_transitions = [
        to_float32_multiarray(*encode_transition(np.full(8, 1e38, np.float32), [0.0, 0.0],
                                                 0.0, zero, False, False)),
        to_float32_multiarray(*encode_transition(zero, [0.0, 0.0], 1e30, zero, False, False)),
        to_float32_multiarray(*encode_transition(zero, [9.0, 0.0], 0.0, zero, False, False)),
        to_float32_multiarray(*encode_transition(np.zeros(5), [0.0, 0.0], 0.0, np.zeros(5),
                                                 False, False)),
        array('obs', np.zeros(50))]
    bad_events = ['[' * 100_000, '{"event": "end"}', '{"event": "end", "return": null}',
                  '{"event": "end", "outcome": ' + '[' * 3000 + ']' * 3000 + '}',
                  'x' * 200_000, '{"event": "start", "episode": "NaN"}']
    # first listen: the trainer's latched weights are the message to replay later; and let
    # discovery match every publisher with the nodes, so the counts compare with what was sent
    listen_until = time.monotonic() + 10.0
    while time.monotonic() < listen_until and not (
            first_real and all(p.get_subscription_count() > 0 for p in pubs.values())):
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)
    end = time.monotonic() + seconds
    replay_sent = False
    while time.monotonic() < end:
        replay = None
        if first_real and not replay_sent and time.monotonic() > end - seconds / 2:
            m = first_real[0]
            replay = ([(d.label, d.size) for d in m.layout.dim], bytes(m.data))
            replay_sent = True
        for layout, payload in forged_weights(replay):
            pubs['weights'].publish(to_uint8_multiarray(layout, payload))
            sent['weights'] += 1
        for msg in bad_observations:
            pubs['observation'].publish(msg)
            sent['observation'] += 1
        for msg in bad_commands:
            pubs['command'].publish(msg)
            sent['command'] += 1
        for msg in bad_transitions:
            pubs['transition'].publish(msg)
            sent['transition'] += 1
        for text in bad_events:
            pubs['episode'].publish(String(data=text))
            sent['episode'] += 1
        time.sleep(0.2)
    sent['replayed'] = replay_sent
    print(json.dumps(sent))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
