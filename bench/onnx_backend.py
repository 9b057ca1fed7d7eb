# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The policy node's two backends side by side: decision latency and resident memory.

    python bench/onnx_backend.py          # measure, store in results.json, re-render RESULTS.md

Latency: PolicyRuntime.decide (what policy_node runs per observation: checks, decision,
diagnostics) with the single shipped policy (`ua2mdc_lander`), torch backend (the .pt)
against onnx backend (the exported .onnx), on the same observations, in alternating rounds,
1 thread each.
Memory: the resident set (VmRSS) of a real policy_node process per backend, after it has
answered 500 lock-step observations; each backend started twice, alternating, median kept.
"""

import json
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

BACKENDS = ('torch', 'onnx')


def decision_latency(rounds: int = 5, per_round: int = 1000) -> dict:
    from policies.cpu import configure_cpu
    from ua2mdc_ros.runtime.policy_loading import DecisionSettings, load_policy
    from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
    configure_cpu(1)
    rng = np.random.default_rng(0)
    observations = rng.normal(0.0, 0.5, size=(per_round, 8)).astype(np.float32)
    samples = {(b, m): [] for b in BACKENDS for m in ('explore', 'deploy')}
    runtimes = {}
    for backend in BACKENDS:
        # the single policy (a crowd flies deployed only: bench/crowd.py measures it)
        policy, version = load_policy('ua2mdc_lander', 'ua2mdc', 8, [-1, -1], [1, 1], 0,
                                      backend)[:2]
        runtimes[backend] = PolicyRuntime(policy, version, DecisionSettings(), 50.0)
    for round_index in range(rounds):
        order = BACKENDS if round_index % 2 == 0 else BACKENDS[::-1]
        for backend in order:
            runtime = runtimes[backend]
            for mode in ('explore', 'deploy'):
                runtime.settings.mode = mode
                for obs in observations[:50]:  # warm
                    runtime.decide(obs)
                for obs in observations:
                    started = time.perf_counter()
                    runtime.decide(obs)
                    samples[(backend, mode)].append(time.perf_counter() - started)
    out = {}
    for (backend, mode), values in samples.items():
        ms = np.array(values) * 1e3
        out.setdefault(backend, {})[mode] = {
            'p50_ms': float(np.percentile(ms, 50)), 'p99_ms': float(np.percentile(ms, 99)),
            'samples': int(ms.size)}
    return out


def process_tree(pid: int) -> list:
    """Pid and its descendants (a launcher may start the interpreter as a child)."""
    pids, pending = [], [pid]
    while pending:
        current = pending.pop()
        pids.append(current)
        for task in Path(f'/proc/{current}/task').iterdir():
            children = (task / 'children').read_text().split()
            pending.extend(int(c) for c in children)
    return pids


def resident_mb(pid: int) -> float:
    """Return the VmRSS of a process and its descendants, MB."""
    total = 0
    for member in process_tree(pid):
        for line in Path(f'/proc/{member}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                total += int(line.split()[1])
    return total / 1024.0


def node_memory(repeats: int = 2, observations: int = 500) -> dict:
    import ros_loop
    found = {b: [] for b in BACKENDS}
    with tempfile.TemporaryDirectory() as tmp:
        bench = ros_loop.RosBench(Path(tmp))
        try:
            for repeat in range(repeats):
                for backend in (BACKENDS if repeat % 2 == 0 else BACKENDS[::-1]):
                    process = bench.start('policy_node', '-p', f'backend:={backend}', '-p',
                                          'checkpoint:=ua2mdc_lander')
                    bench.round_trips(observations, 0.0)
                    found[backend].append(resident_mb(process.pid))
                    bench.stop_all()
        finally:
            bench.close()
    return {b: {'rss_mb': statistics.median(v), 'runs_mb': v} for b, v in found.items()}


def measure(quick: bool = False) -> dict:
    return {'decision': decision_latency(rounds=2 if quick else 5,
                                         per_round=100 if quick else 1000),
            'node_memory': node_memory(repeats=1 if quick else 2,
                                       observations=50 if quick else 500)}


def main() -> int:
    from machine import machine
    import report
    path = HERE / 'results.json'
    results = json.loads(path.read_text())
    results['onnx_backend'] = {'machine': machine(), **measure()}
    path.write_text(json.dumps(results, indent=1) + '\n')
    (HERE / 'RESULTS.md').write_text(report.render(results))
    print(json.dumps(results['onnx_backend'], indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
