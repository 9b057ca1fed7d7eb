# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Soak: the policy node at 50 Hz for 10 minutes, with a slow subscriber on its uncertainty.

    python bench/soak.py                    # 600 s; stores the 'soak' section of results.json
    python bench/soak.py --seconds 60       # a shorter look

A probe vehicle sends an observation every 20 ms and waits for the command; a command that
has not arrived before the next observation is due is a deadline miss. A second process
subscribes to /ua2mdc/uncertainty with a callback that takes 100 ms (a slow logger or a
plotting tool), so the policy publishes into a reader that cannot keep up. The policy node's
resident memory (VmRSS, with its children) is sampled every 10 s: it must stay flat.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

SLOW_SUBSCRIBER = r"""
import sys, time
import rclpy
from std_msgs.msg import Float32MultiArray
from ua2mdc_ros.ros.node_helpers import TELEMETRY_QOS
rclpy.init()
node = rclpy.create_node('slow_subscriber')
count = [0]
def slow(msg):
    count[0] += 1
    time.sleep(0.1)
node.create_subscription(Float32MultiArray, '/ua2mdc/uncertainty', slow, TELEMETRY_QOS)
end = time.monotonic() + float(sys.argv[1])
try:
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
except KeyboardInterrupt:
    pass
print(count[0], flush=True)
"""


def soak(seconds: float) -> dict:
    from onnx_backend import resident_mb
    import ros_loop
    from std_msgs.msg import Float32MultiArray
    from ua2mdc_ros.ros.node_helpers import CONTROL_QOS
    from ua2mdc_ros.ros.ros_messages import to_float32_multiarray
    from ua2mdc_ros.wire.interface import encode_segments
    with tempfile.TemporaryDirectory() as tmp:
        bench = ros_loop.RosBench(Path(tmp))
        try:
            policy = bench.start('policy_node')
            slow = subprocess.Popen([sys.executable, '-c', SLOW_SUBSCRIBER, str(seconds + 20)],
                                    stdout=subprocess.PIPE, text=True,
                                    env=dict(os.environ, PYTHONPATH=str(HERE.parent)))
            received = []
            sub = bench.node.create_subscription(
                Float32MultiArray, '/lander/command',
                lambda m: received.append(time.perf_counter()), CONTROL_QOS)
            pub = bench.node.create_publisher(Float32MultiArray, '/lander/observation',
                                              CONTROL_QOS)
            bench.spin_until(lambda: pub.get_subscription_count() > 0, 30)
            time.sleep(5.0)  # the slow subscriber's discovery
            rng = np.random.default_rng(0)
            period, sent, misses, latencies = 0.02, 0, 0, []
            rss = [(0.0, resident_mb(policy.pid))]
            started = time.perf_counter()
            next_send = started
            while time.perf_counter() - started < seconds:
                obs = rng.normal(0.0, 0.5, 8).astype(np.float32)
                before = len(received)
                send_time = time.perf_counter()
                pub.publish(to_float32_multiarray(*encode_segments([('observation', obs)])))
                sent += 1
                next_send += period
                answered = bench.spin_until(lambda: len(received) > before,
                                            max(0.0, next_send - time.perf_counter()))
                if answered:
                    latencies.append((received[-1] - send_time) * 1e3)
                else:
                    misses += 1
                while time.perf_counter() < next_send:
                    bench.rclpy.spin_once(bench.node, timeout_sec=0.0)
                elapsed = time.perf_counter() - started
                if elapsed - rss[-1][0] >= 10.0:
                    rss.append((elapsed, resident_mb(policy.pid)))
            bench.node.destroy_subscription(sub)
            slow.send_signal(signal.SIGINT)
            slow_count = slow.communicate(timeout=30)[0].strip()
        finally:
            bench.close()
    ms = np.array(latencies)
    return {'seconds': seconds, 'rate_hz': 1 / period, 'observations': sent,
            'deadline_misses': misses, 'round_trip_ms_p50': float(np.percentile(ms, 50)),
            'round_trip_ms_p99': float(np.percentile(ms, 99)),
            'round_trip_ms_max': float(ms.max()),
            'rss_mb': {'start': rss[0][1], 'end': rss[-1][1],
                       'max': max(r for _, r in rss), 'samples': rss},
            'slow_subscriber_callbacks': int(slow_count) if slow_count.isdigit() else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--output', type=Path, default=HERE / 'results.json')
    args = parser.parse_args(argv)
    from machine import machine
    import report
    result = {'machine': machine(), **soak(args.seconds)}
    report.store_section(args.output, 'soak', result)
    print(json.dumps({k: v for k, v in result.items() if k != 'machine'}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
