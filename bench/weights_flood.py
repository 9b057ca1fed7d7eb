# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Genuine weights through a flood of forged ones, against a real policy_node (issue 44.2).

    python bench/weights_flood.py          # measure, store in results.json, re-render RESULTS.md
    python bench/weights_flood.py --quick  # 10 s per rate, to try it

A policy_node follows a trainer (checkpoint none, the lander's sizes). This process is the
trainer and the vehicle: it ships genuinely signed weights (the policy's networks, as
trainer_node ships them, with the nodes' key) every SHIP_EVERY_S, and sends observations at
50 Hz, reading the weights version each decision flew. The tests' rogue neighbour
(test/rogue_neighbour.py --forged-weights) floods /ua2mdc/weights with forged messages (a random
signature over a header claiming newer weights, a 1 kB body: the cheapest forgery to send) at
0, 100, 1000 and 5000 a second. A shipment
counts as flown when a decision flies its version within 1 s of it being sent. Goal: >= 95 %
at every rate. Also: the policy's refusals counted (how many forged it read), and the
observation -> command round trips during the flood.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

RATES = (0, 100, 1000, 5000)     # forged messages a second
SHIP_EVERY_S = 2.0
FLOWN_WITHIN_S = 1.0
OBSERVATION_HZ = 50.0


class Trainer:
    """Genuine shipments: the policy's networks, signed with the nodes' key, newer each time."""

    def __init__(self):
        from policies.files.checkpoint import (checkpoint_dict, make_agent, POLICY_NETWORKS,
                                               to_bytes)
        from ua2mdc_ros.wire.weights_auth import load_or_create_key
        agent = make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0])
        self.body = to_bytes(checkpoint_dict(agent, {}, POLICY_NETWORKS))
        self.key = load_or_create_key()[0]
        self.run = time.time_ns()
        self.counter = 0

    def next_message(self):
        from ua2mdc_ros.ros.ros_messages import to_uint8_multiarray
        from ua2mdc_ros.wire.weights_auth import sign_weights, WeightsVersion
        self.counter += 1
        updates = 100 * self.counter
        return self.counter, to_uint8_multiarray(
            *sign_weights(self.key, WeightsVersion(self.run, self.counter), updates, self.body))


def fly_through_flood(bench, trainer, rate: float, seconds: float) -> dict:
    """One rate: ship every SHIP_EVERY_S while the forger floods; -> what flew and when."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float32MultiArray, UInt8MultiArray
    from ua2mdc_ros.ros.node_helpers import CONTROL_QOS, LATCHED_QOS, TELEMETRY_QOS
    from ua2mdc_ros.ros.ros_messages import from_multiarray, to_float32_multiarray
    from ua2mdc_ros.wire.interface import decode_segments, encode_segments, UNCERTAINTY_LABELS
    node = bench.node
    flown = {}      # version -> first time a decision flew it
    answers = []    # (sent, answered) of each observation

    def on_uncertainty(msg):
        version = int(decode_segments(*from_multiarray(msg),
                                      UNCERTAINTY_LABELS)['weights_version'][0])
        flown.setdefault(version, time.perf_counter())
    subs = [node.create_subscription(Float32MultiArray, '/lander/uncertainty', on_uncertainty,
                                     TELEMETRY_QOS),
            node.create_subscription(Float32MultiArray, '/lander/command',
                                     lambda m: answers.append(time.perf_counter()), CONTROL_QOS)]
    refused = []
    subs.append(node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: refused.extend(int(kv.value) for s in m.status if s.name ==
                                 'ua2mdc: policy_node' for kv in s.values
                                 if kv.key == 'weights_refused'), TELEMETRY_QOS))
    observation_pub = node.create_publisher(Float32MultiArray, '/lander/observation',
                                            CONTROL_QOS)
    weights_pub = node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS)
    bench.spin_until(lambda: observation_pub.get_subscription_count() > 0 and
                     weights_pub.get_subscription_count() > 0 and refused, 30)
    refused_before = refused[-1]
    forger = None
    if rate:
        forger = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'rogue_neighbour.py'),
                                   '--forged-weights', str(rate), str(seconds + 2)],
                                  stdout=subprocess.PIPE, text=True,
                                  env=dict(os.environ, OMP_NUM_THREADS='1'))
        assert forger.stdout.readline().strip() == 'flooding'
    rng = np.random.default_rng(0)
    shipped, sent_at = {}, []
    started = time.perf_counter()
    next_ship, next_observation = started + 0.5, started
    while time.perf_counter() - started < seconds:
        now = time.perf_counter()
        if now >= next_observation:
            observation_pub.publish(to_float32_multiarray(*encode_segments(
                [('observation', rng.normal(size=8).astype(np.float32))])))
            sent_at.append(now)
            next_observation += 1.0 / OBSERVATION_HZ
        if now >= next_ship:
            counter, message = trainer.next_message()
            weights_pub.publish(message)
            shipped[counter] = time.perf_counter()
            next_ship += SHIP_EVERY_S
        bench.rclpy.spin_once(node, timeout_sec=0.001)
    bench.spin_until(lambda: False, FLOWN_WITHIN_S + 1.5)   # the last shipment, diagnostics
    flood_report = {'sent': 0, 'seconds': seconds}
    if forger is not None:
        flood_report = json.loads(forger.communicate(timeout=30)[0].strip().splitlines()[-1])
    for sub in subs:
        node.destroy_subscription(sub)
    node.destroy_publisher(observation_pub)
    node.destroy_publisher(weights_pub)
    # a shipment flies when a decision flies its version, or a newer one (it was superseded
    # while queued: the policy installs the newest it has, as it should)
    delays = []
    for counter, at in shipped.items():
        first = min((t for v, t in flown.items() if v >= counter), default=None)
        delays.append(None if first is None else first - at)
    within = [d for d in delays if d is not None and d <= FLOWN_WITHIN_S]
    trips = np.array([a - s for s, a in zip(sent_at, answers)]) * 1e3
    return {'forged_per_s': rate, 'forged_sent': flood_report['sent'],
            'forged_rate_achieved': flood_report['sent'] / flood_report['seconds'],
            'shipments': len(shipped), 'flown_within_1s': len(within),
            'flown_fraction': len(within) / len(shipped),
            'delay_ms_p50': float(np.median([d * 1e3 for d in within])) if within else None,
            'delay_ms_max': max(d * 1e3 for d in within) if within else None,
            'policy_refusals_counted': refused[-1] - refused_before,
            'observations': len(sent_at), 'commands': len(answers),
            'round_trip_ms_p50': float(np.percentile(trips, 50)) if trips.size else None,
            'round_trip_ms_p99': float(np.percentile(trips, 99)) if trips.size else None}


def measure(quick: bool = False) -> dict:
    from ros_loop import RosBench
    seconds = 10.0 if quick else 30.0
    with tempfile.TemporaryDirectory() as tmp:
        os.environ['ROS_HOME'] = tmp       # the nodes' weights key, created by Trainer
        trainer = Trainer()
        bench = RosBench(Path(tmp))
        try:
            bench.start('policy_node', '-p', 'checkpoint:=none', '-p', 'follow_trainer:=true',
                        '-p', 'input_timeout_s:=60.0')
            rows = [fly_through_flood(bench, trainer, rate, seconds) for rate in RATES]
        finally:
            bench.close()
    return {'seconds_per_rate': seconds, 'ship_every_s': SHIP_EVERY_S,
            'weights_bytes': len(trainer.body), 'rates': rows}


def main() -> int:
    from machine import machine
    import report
    section = {'machine': machine(), **measure('--quick' in sys.argv)}
    report.store_section(HERE / 'results.json', 'weights_flood', section)
    print(json.dumps(section, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
