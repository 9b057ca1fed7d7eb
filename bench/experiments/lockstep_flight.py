# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A validation flight's speed through ROS: lock-step steps/s, our nodes against a variant of them.

    python bench/experiments/lockstep_flight.py                  # 2 alternating rounds of 25 s
    python bench/experiments/lockstep_flight.py --record    # and records/16_lockstep_flight.json
    python bench/experiments/lockstep_flight.py --compare executors --record   # records/17_...

--compare handlers (the default): with and without rclpy's event handlers, below.
--compare executors: the executor our nodes spin in (ua2mdc_ros.ros.node_helpers.node_executor:
rclpy's EventsExecutor) against rclpy's SingleThreadedExecutor, by a sitecustomize as below.

A validation through ROS is a lock-step flight: sim_bridge steps on each command, policy_node
decides deployed (UA2-MDC, a validated best.pt), a monitor listens; each step wakes the bridge
and the policy in turn. Our nodes are `WatchedNode`s (ua2mdc_ros.ros.endpoints): their endpoints
carry none of the two QoS event handlers rclpy gives each endpoint by default, which the
executor puts into its wait set again at every wake-up. This flies the same flight both ways,
in alternating rounds (the `defaults` variant puts rclpy's handlers back, by a sitecustomize on
the nodes' PYTHONPATH), and in one process as in-process validation flies it (the peer), and
times one `spin_once` of an idle node of our size both ways. Run on a
quiet machine (pause training runs first).
"""

import argparse
import json
import os
from pathlib import Path
import random
import re
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Optional

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE.parent))

from machine import machine  # noqa: E402

RECORD = HERE / 'records' / '16_lockstep_flight.json'
CHECKPOINT = ROOT / 'results' / 'runs' / 'ua2mdc_alpha0.1_val_seed3' / 'best.pt'
# the nodes' endpoints as rclpy makes them by default: each with its two event handlers
DEFAULTS = """
from rclpy.node import Node
import ua2mdc_ros.ros.endpoints as endpoints
endpoints.WatchedNode.create_publisher = Node.create_publisher
endpoints.WatchedNode.create_subscription = Node.create_subscription
"""
# the nodes spinning in rclpy's SingleThreadedExecutor, as before node_executor chose the other
SINGLE = """
from rclpy.executors import SingleThreadedExecutor
import ua2mdc_ros.ros.node_helpers as node_helpers
node_helpers.node_executor = lambda node, stop, events: SingleThreadedExecutor()
"""
# --compare: (our nodes' variant name, the other's name, the other's sitecustomize, record)
COMPARISONS = {
    'handlers': ('watched', 'defaults', DEFAULTS, RECORD, 'lockstep_flight'),
    'executors': ('events', 'single', SINGLE, HERE / 'records' / '17_events_executor.json',
                  'lockstep_executor'),
}
EPISODE_LINE = re.compile(r'\[(\d+\.\d+)\] \[v\.sim_bridge\]: episode \d+: \w+, return '
                          r'[-\d.]+, (\d+) steps')


def executables() -> Path:
    from ua2mdc_ros.ros.setups import installed_paths
    return installed_paths()[0]


def flight_rate(seconds: float, sitecustomize: Optional[str], folder: Path) -> float:
    """Fly the lock-step flight; -> steps/s between episode ends within `seconds` (warm)."""
    env = dict(os.environ, OMP_NUM_THREADS='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(random.randint(100, 200)))
    if sitecustomize:
        (folder / 'sitecustomize.py').write_text(sitecustomize)
        env['PYTHONPATH'] = f"{folder}{os.pathsep}{env.get('PYTHONPATH', '')}"
    bin_dir = executables()
    commands = {
        'policy': ['policy_node', '-p', f'checkpoint:={CHECKPOINT}', '-p', 'mode:=deploy'],
        'monitor': ['monitor', '-p', 'episodes:=0'],
        'bridge': ['sim_bridge', '-p', 'mode:=lockstep', '-p', 'episodes:=0', '-p',
                   'scenario:=extreme', '-p', 'seed:=8001']}
    logs = {name: folder / f'{name}.log' for name in commands}
    procs = [subprocess.Popen([str(bin_dir / exe), '--ros-args', '-r', '__ns:=/v', *args],
                              stdout=open(logs[name], 'w'), stderr=subprocess.STDOUT, env=env)
             for name, (exe, *args) in commands.items()]
    try:
        deadline = time.monotonic() + 60
        while not EPISODE_LINE.search(logs['bridge'].read_text()):   # flying, warm
            if time.monotonic() > deadline:
                raise RuntimeError('no episode within 60 s:\n' + logs['bridge'].read_text())
            time.sleep(0.2)
        started = time.time()
        time.sleep(seconds)
        ended = time.time()
    finally:
        for proc in procs:
            proc.send_signal(2)
        for proc in procs:
            proc.wait(20)
    ends = [(float(t), int(steps)) for t, steps in EPISODE_LINE.findall(
        logs['bridge'].read_text()) if started <= float(t) <= ended]
    if len(ends) < 2:
        raise RuntimeError(f'fewer than two episodes ended in {seconds} s')
    return sum(steps for _, steps in ends[1:]) / (ends[-1][0] - ends[0][0])


def in_process_rate(episodes: int = 12) -> float:
    """Fly the same policy in one process, as in-process validation flies it -> steps/s."""
    import torch
    from policies.files.checkpoint import load_agent
    from ua2mdc_ros.tools.evaluate import evaluate_scenario
    torch.set_num_threads(1)
    agent = load_agent(CHECKPOINT)
    evaluate_scenario(agent, 'extreme', 1, 8001, 'extreme', {}, quiet=True)   # warm
    started = time.perf_counter()
    records = evaluate_scenario(agent, 'extreme', episodes, 8001, 'extreme', {}, quiet=True)
    return sum(record.steps for record in records) / (time.perf_counter() - started)


def spin_once_us(defaults: bool, calls: int = 2000) -> float:
    """Mean time of one spin_once of an idle node of our size (8 publishers, 5 subscriptions)."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float32MultiArray
    from ua2mdc_ros.ros.endpoints import WatchedNode
    node = (Node if defaults else WatchedNode)(f'spin_{"defaults" if defaults else "watched"}')
    for index in range(8):
        node.create_publisher(Float32MultiArray, f'out{index}', 10)
    for index in range(5):
        node.create_subscription(Float32MultiArray, f'in{index}', lambda msg: None, 10)
    node.create_timer(1.0, lambda: None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    started = time.perf_counter()
    for _ in range(calls):
        executor.spin_once(timeout_sec=0)
    elapsed = time.perf_counter() - started
    executor.shutdown()
    node.destroy_node()
    return elapsed / calls * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--seconds', type=float, default=25.0)
    parser.add_argument('--record', action='store_true')
    parser.add_argument('--compare', choices=sorted(COMPARISONS), default='handlers')
    args = parser.parse_args(argv)
    ours, other, sitecustomize, record, kind = COMPARISONS[args.compare]
    results = {'kind': kind, 'machine': machine(), 'seconds': args.seconds}
    if args.compare == 'handlers':
        import rclpy
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))
        rclpy.init()
        spins = {'watched': [], 'defaults': []}
        for _ in range(5):
            for variant in spins:
                spins[variant].append(spin_once_us(variant == 'defaults'))
        rclpy.shutdown()
        results['spin_once_us'] = {k: statistics.median(v) for k, v in spins.items()}
        print(f"spin_once of an idle node: watched {results['spin_once_us']['watched']:.0f} us, "
              f"rclpy defaults {results['spin_once_us']['defaults']:.0f} us")
    rounds = []
    for index in range(args.rounds):
        order = (ours, other) if index % 2 == 0 else (other, ours)
        rates = {'in_process': in_process_rate()}
        for variant in order:
            with tempfile.TemporaryDirectory() as tmp:
                rates[variant] = flight_rate(args.seconds, None if variant == ours else
                                             sitecustomize, Path(tmp))
        rounds.append({**rates, 'ratio': rates[ours] / rates[other],
                       'over_in_process': rates[ours] / rates['in_process']})
        print(f'round {index + 1}: {ours} {rates[ours]:.1f} steps/s, {other} {rates[other]:.1f} '
              f"steps/s, in-process {rates['in_process']:.1f} steps/s", flush=True)
    results.update({
        'rounds': rounds, 'median_ratio': statistics.median(r['ratio'] for r in rounds),
        'median_over_in_process': statistics.median(r['over_in_process'] for r in rounds)})
    print(f"flight median ratio {ours} / {other} {results['median_ratio']:.2f}")
    if args.record:
        record.write_text(json.dumps(results, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
