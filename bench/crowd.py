# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A crowd's decision (policies/safety/crowd.py) beside the single policy's: in-process and over ROS.

    python bench/crowd.py          # measure, store in results.json, re-render RESULTS.md

In-process: PolicyRuntime.decide (what policy_node runs per observation: checks, decision,
diagnostics), deployed, on the same observations in alternating rounds, 1 thread: the single
shipped policy (5 candidates, 5 critics), crowds of 3 and 4 members judged by 10 UA2-MDC critics
(the two best UA2-MDC runs'), the shipped crowd (torch and its ONNX export).
Over ROS: observation -> command round trips to a real policy_node at 50 Hz, the single
policy against the shipped crowd, alternating, with the node's own in-node p99.
Targets (issue 48): decision p99 <= 2 ms in-process with 3-4 members and 10 critics; the ROS
loop at 50 Hz p99 <= 5 ms.
"""

import json
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

RUNS = ROOT / 'results' / 'runs'
UA2MDC = [RUNS / f'ua2mdc_alpha0.1_val_seed{s}' / 'best.pt' for s in (3, 4)]
TD3 = [RUNS / f'td3_val_seed{s}' / 'best.pt' for s in (2, 4)]
SMALL_CROWDS = {'crowd of 3 (10 critics)': UA2MDC + TD3[:1],
                'crowd of 4 (10 critics)': UA2MDC + TD3}


def deciders() -> dict:
    """{label: (policy, weights version)}, all flying the lander's sizes."""
    from policies.safety.crowd import CrowdRule
    from ua2mdc_ros.runtime.policy_loading import load_policy
    from ua2mdc_ros.tools.make_crowd import build_crowd
    found = {'single policy (5 candidates)':
             load_policy('ua2mdc_lander', 'ua2mdc', None, None, None, 0)[:2]}
    for label, members in SMALL_CROWDS.items():
        found[label] = (build_crowd(members, UA2MDC, CrowdRule('judged')), 0)
    found['shipped crowd, torch'] = load_policy('', 'ua2mdc', None, None, None, 0)[:2]
    found['shipped crowd, onnx'] = load_policy('', 'ua2mdc', None, None, None, 0, 'onnx')[:2]
    return found


def members_of(policy) -> int:
    """Return a crowd's members (torch or onnx: its config says), 0 for a single policy."""
    config = getattr(policy, 'config', None)
    return int(config.get('num_members', 0)) if isinstance(config, dict) else 0


def decision_latency(rounds: int = 5, per_round: int = 1000) -> dict:
    from policies.cpu import configure_cpu
    from ua2mdc_ros.runtime.policy_loading import DecisionSettings
    from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
    configure_cpu(1)
    observations = np.random.default_rng(0).normal(0.0, 0.5, (per_round, 8)).astype(np.float32)
    runtimes = {label: PolicyRuntime(policy, version, DecisionSettings(), 50.0)
                for label, (policy, version) in deciders().items()}
    samples = {label: [] for label in runtimes}
    for round_index in range(rounds):
        order = list(runtimes) if round_index % 2 == 0 else list(runtimes)[::-1]
        for label in order:
            runtime = runtimes[label]
            for obs in observations[:50]:   # warm
                runtime.decide(obs)
            for obs in observations:
                started = time.perf_counter()
                runtime.decide(obs)
                samples[label].append(time.perf_counter() - started)
    out = {}
    for label, values in samples.items():
        ms = np.array(values) * 1e3
        policy = runtimes[label].agent
        out[label] = {'p50_ms': float(np.percentile(ms, 50)),
                      'p99_ms': float(np.percentile(ms, 99)), 'samples': int(ms.size),
                      'members': members_of(policy),
                      'parameters': int(policy.parameter_count())}
    return out


def ros_loop(repeats: int = 2, count: int = 1000) -> dict:
    """50 Hz round trips to a real policy_node: the single policy and the shipped crowd."""
    import ros_loop as loop
    policies = {'single policy': ('-p', 'checkpoint:=ua2mdc_lander'), 'shipped crowd': ()}
    found = {label: [] for label in policies}
    with tempfile.TemporaryDirectory() as tmp:
        bench = loop.RosBench(Path(tmp))
        try:
            for repeat in range(repeats):
                for label in (list(policies) if repeat % 2 == 0 else list(policies)[::-1]):
                    bench.start('policy_node', *policies[label])
                    found[label].append(bench.round_trips(count, 50.0))
                    bench.stop_all()
        finally:
            bench.close()
    return {label: {'p50_ms': float(np.median([r['p50_ms'] for r in runs])),
                    'p99_ms': float(max(r['p99_ms'] for r in runs)),
                    'in_node_p99_ms': float(max(r['in_node'].get('in_node_ms_p99', np.nan)
                                                for r in runs)),
                    'runs': runs}
            for label, runs in found.items()}


def measure(quick: bool = False) -> dict:
    return {'decision': decision_latency(rounds=2 if quick else 5,
                                         per_round=100 if quick else 1000),
            'ros_loop_50hz': ros_loop(repeats=1 if quick else 2, count=100 if quick else 1000)}


def main() -> int:
    from machine import machine
    import report
    section = {'machine': machine(), **measure('--quick' in sys.argv)}
    report.store_section(HERE / 'results.json', 'crowd', section)
    print(json.dumps(section, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
