# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The ROS loop, measured between separate processes of the installed executables.

Observation -> command round trips, weight shipping, and lock-step training through ROS.
"""

import os
from pathlib import Path
import random
import subprocess
import time

import numpy as np


def executable(name: str) -> str:
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('ua2mdc_ros')) / 'lib' / 'ua2mdc_ros' / name)


class RosBench:
    def __init__(self, workdir: Path):
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        import rclpy
        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('ua2mdc_bench_probe')
        self.workdir = workdir
        self.procs = []

    def start(self, exe, *args):
        log = open(self.workdir / f'{exe}.log', 'w')
        proc = subprocess.Popen([executable(exe), '--ros-args', *args], stdout=log,
                                stderr=subprocess.STDOUT, cwd=self.workdir,
                                env=dict(os.environ, OMP_NUM_THREADS='1'))
        self.procs.append(proc)
        return proc

    def stop_all(self):
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(2)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        self.procs = []

    def close(self):
        self.stop_all()
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    def spin_until(self, condition, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.001)
            if condition():
                return True
        return False

    def start_training(self, checkpoint_dir: str = "''", *bridge_args, trainer_args=()):
        """
        Start the train setup's three nodes: trainer, a policy following it, a paced bridge.

        -> (trainer, policy, bridge) processes. UA2-MDC, one update per transition, a 200,000
        replay memory; bridge_args go to sim_bridge.
        """
        trainer = self.start('trainer_node', '-p', f'checkpoint_dir:={checkpoint_dir}', '-p',
                             'buffer_size:=200000', '-p', 'publish_every_updates:=250',
                             *trainer_args)
        policy = self.start('policy_node', '-p', 'mode:=explore', '-p', 'checkpoint:=none', '-p',
                            'follow_trainer:=true')
        bridge = self.start('sim_bridge', '-p', 'max_unlearned:=4', *bridge_args)
        return trainer, policy, bridge

    def training_stats(self):
        """
        Collect the /ua2mdc/training messages.

        -> (list that fills with (time, {label: value}) per /ua2mdc/training message,
        the subscription).
        """
        from std_msgs.msg import Float32MultiArray
        from ua2mdc_ros.ros.node_helpers import TELEMETRY_QOS
        stats = []
        sub = self.node.create_subscription(
            Float32MultiArray, '/ua2mdc/training',
            lambda m: stats.append((time.perf_counter(),
                                    dict(zip([d.label for d in m.layout.dim], m.data)))),
            TELEMETRY_QOS)
        return stats, sub

    def training_window(self, stats, sub, warmup: float, seconds: float):
        """
        Wait for the trainer's first update, skip `warmup` s, then watch `seconds` s of training.

        Stops every node afterwards. -> (first, last) of the stats in the window, and its length.
        """
        if not self.spin_until(lambda: bool(stats) and stats[-1][1]['updates'] > 0, 90):
            raise RuntimeError('the trainer did not start updating')
        self.spin_until(lambda: False, warmup)
        first = stats[-1]
        self.spin_until(lambda: False, seconds)
        last = stats[-1]
        self.node.destroy_subscription(sub)
        self.stop_all()
        return first[1], last[1], last[0] - first[0]

    # -- measurements ------------------------------------------------------------------------
    def round_trips(self, count: int, rate_hz: float = 0.0) -> dict:
        """
        Send an observation as a probe vehicle would and wait for its command.

        rate_hz 0 sends the next at once (lock-step at full speed).
        """
        from std_msgs.msg import Float32MultiArray
        from ua2mdc_ros.ros.node_helpers import CONTROL_QOS
        from ua2mdc_ros.ros.ros_messages import to_float32_multiarray
        from ua2mdc_ros.wire.interface import encode_segments
        received = []
        sub = self.node.create_subscription(Float32MultiArray, '/lander/command',
                                            lambda m: received.append(time.perf_counter()),
                                            CONTROL_QOS)
        pub = self.node.create_publisher(Float32MultiArray, '/lander/observation', CONTROL_QOS)
        self.spin_until(lambda: pub.get_subscription_count() > 0, 30)
        rng = np.random.default_rng(0)
        times = []
        period = 1.0 / rate_hz if rate_hz else 0.0
        next_send = time.perf_counter()
        for i in range(count + 50):
            while time.perf_counter() < next_send:
                pass
            before = len(received)
            sent = time.perf_counter()
            pub.publish(to_float32_multiarray(*encode_segments(
                [('observation', rng.normal(size=8).astype(np.float32))])))
            if not self.spin_until(lambda: len(received) > before, 5):
                raise RuntimeError('policy_node did not answer')
            if i >= 50:
                times.append(received[-1] - sent)
            next_send = sent + period
        self.node.destroy_subscription(sub)
        self.node.destroy_publisher(pub)
        ms = np.array(times) * 1e3
        return {'round_trips': count, 'rate_hz': rate_hz or 'lockstep',
                'p50_ms': float(np.percentile(ms, 50)), 'p99_ms': float(np.percentile(ms, 99)),
                'in_node': self.policy_in_node_latency()}

    def policy_in_node_latency(self) -> dict:
        """
        Read policy_node's own decision latency.

        policy_node's own observation -> command time over its last 500 observations, from
        its next /diagnostics message (nothing is sent meanwhile, so the window is this run).
        """
        from diagnostic_msgs.msg import DiagnosticArray
        found = {}

        def on_diagnostics(msg):
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if 'policy_node' in status.name and 'in_node_ms_p99' in values:
                    found.update({k: float(values[k]) for k in
                                  ('in_node_ms_p50', 'in_node_ms_p99', 'in_node_samples')})

        sub = self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
        self.spin_until(lambda: bool(found), 5)
        self.node.destroy_subscription(sub)
        return found

    def weight_shipping(self, repeats: int = 10) -> dict:
        """
        Time a weight set from publication to its first decision.

        Publish a full UA2-MDC weight set (what trainer_node ships) and time until the
        policy_node decides with it: transport, signature check, validation and load included.
        """
        from policies import make_agent
        from std_msgs.msg import Float32MultiArray, UInt8MultiArray
        from ua2mdc_ros.ros.node_helpers import CONTROL_QOS, LATCHED_QOS, TELEMETRY_QOS
        from ua2mdc_ros.ros.ros_messages import (from_multiarray, to_float32_multiarray,
                                                 to_uint8_multiarray)
        from ua2mdc_ros.runtime.learner import Learner
        from ua2mdc_ros.wire.interface import decode_segments, encode_segments, UNCERTAINTY_LABELS
        from ua2mdc_ros.wire.weights_auth import load_or_create_key
        key = load_or_create_key()[0]   # the default key, as the policy node's
        trainer = Learner(make_agent('ua2mdc', 8, [-1, -1], [1, 1]))
        versions = []
        sub = self.node.create_subscription(
            Float32MultiArray, '/ua2mdc/uncertainty',
            lambda m: versions.append(decode_segments(*from_multiarray(m), UNCERTAINTY_LABELS)
                                      ['weights_version'][0]), TELEMETRY_QOS)
        obs_pub = self.node.create_publisher(Float32MultiArray, '/lander/observation',
                                             CONTROL_QOS)
        weights_pub = self.node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS)
        self.spin_until(lambda: weights_pub.get_subscription_count() > 0, 30)
        observation = to_float32_multiarray(*encode_segments([('observation', np.zeros(8))]))
        times, export_ms, size = [], [], 0
        for _ in range(repeats):
            trainer.agent.num_updates += 1000
            started = time.perf_counter()
            layout, payload = trainer.export_weights(key)
            msg = to_uint8_multiarray(layout, payload)
            export_ms.append((time.perf_counter() - started) * 1e3)
            size = len(payload)
            weights_pub.publish(msg)
            target = trainer.weights_version

            def adopted():
                obs_pub.publish(observation)
                return bool(versions) and versions[-1] >= target
            if not self.spin_until(adopted, 20):
                raise RuntimeError('policy_node did not adopt the weights')
            times.append((time.perf_counter() - started) * 1e3)
        self.node.destroy_subscription(sub)
        return {'bytes': size, 'repeats': repeats, 'export_ms_p50': float(np.median(export_ms)),
                'ship_to_first_decision_ms_p50': float(np.median(times)),
                'ship_to_first_decision_ms_max': float(np.max(times))}

    def ros_training_rate(self, seconds: float = 60.0, warmup: float = 20.0,
                          trainer_args=()) -> dict:
        """
        Measure training steps per second through the three nodes.

        sim_bridge (lock-step, paced by the trainer) + policy_node (explore) + trainer_node
        (1 update per transition, and trainer_args): training steps per second, read off
        /ua2mdc/training.
        """
        stats, sub = self.training_stats()
        self.start_training("''", '-p', 'command_timeout_s:=5.0', trainer_args=trainer_args)
        first, last, dt = self.training_window(stats, sub, warmup, seconds)
        # the learner's own report: the share of time it waited for transitions, owing nothing
        idle = [s['learner_idle_fraction'] for t, s in stats
                if 'learner_idle_fraction' in s and t > stats[-1][0] - dt]
        return {'seconds': dt,
                'updates_per_s': (last['updates'] - first['updates']) / dt,
                'transitions_per_s': (last['transitions'] - first['transitions']) / dt,
                'learner_idle_fraction': sum(idle) / len(idle) if idle else None}
