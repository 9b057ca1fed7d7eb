# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""In-process benchmarks of the core: the update's floor, decision latency, replay memory."""

import os
import time

import numpy as np
from policies import make_agent, seed_everything, Transition
from policies.buffer import ReplayBuffer
from policies.seeding import rng_for
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode


def filled_agent(algorithm='ua2mdc', transitions=2000, warmup_updates=0, seed=0,
                 precision='fp32'):
    """Return a fresh agent with `transitions` random transitions, after `warmup_updates`."""
    seed_everything(seed)
    agent = make_agent(algorithm, 8, [-1, -1], [1, 1], seed=seed)
    agent.set_precision(precision)
    rng = np.random.default_rng(seed)
    for _ in range(transitions):
        agent.store(Transition(rng.normal(size=8), rng.uniform(-1, 1, 2), rng.normal(),
                               rng.normal(size=8), False, False))
    for _ in range(warmup_updates):
        agent.train_step()
    return agent


def time_updates(agent, n: int) -> float:
    """Median seconds of one update (sampling included), over n updates."""
    return median_seconds(agent.train_step, n, warmup=0)


MATMULS = ('mm', 'bmm', 'addmm', 'baddbmm')


class _MatmulRecorder(TorchDispatchMode):
    """Records every matmul an update runs: its op and copies of its inputs, strides kept."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func.overloadpacket.__name__ in MATMULS:
            inputs = [_copy_keeping_layout(a) if isinstance(a, torch.Tensor) else a
                      for a in args]
            self.calls.append((func, inputs, dict(kwargs)))
        return func(*args, **kwargs)


def _copy_keeping_layout(a: torch.Tensor) -> torch.Tensor:
    """Return a copy of a with a's strides; a broadcast (stride-0) view stays a broadcast view."""
    broadcast = [size > 1 and stride == 0 for size, stride in zip(a.shape, a.stride())]
    if any(broadcast):
        viewed = a[tuple(slice(0, 1) if b else slice(None) for b in broadcast)]
        return _copy_keeping_layout(viewed).expand(a.shape)
    return torch.empty_strided(a.shape, a.stride(), dtype=a.dtype).copy_(a)


def median_seconds(fn, reps: int, warmup: int = 10) -> float:
    """Median seconds of one call of fn, over reps calls after `warmup` warm-up calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def dominant_matmul_rate(threads: int, reps: int = 2000) -> float:
    """
    Measure FLOP/s of the critics' hidden-layer matmul.

    FLOP/s of the update's dominant matmul, the critics' hidden layer (5x128x256 @
    5x256x256), alone; also the bench's gauge of how fast the machine is running.
    """
    torch.set_num_threads(threads)
    a, b, c = torch.randn(5, 128, 256), torch.randn(5, 256, 256), torch.empty(5, 128, 256)
    return 2 * 5 * 128 * 256 * 256 / median_seconds(lambda: torch.bmm(a, b, out=c), reps)


def update_floor(threads: int, n: int = 300, rounds: int = 5, precision: str = 'fp32',
                 peers: bool = True) -> dict:
    """
    Return the floor of one UA2-MDC update (its matmuls in `precision`).

    Its matmuls alone, each timed by itself at the very shapes and memory layouts the update gives
    it (inputs recorded from a real update), summed. FLOPs come from torch's flop counter;
    everything that is not a matmul (elementwise work, Adam, the loss, autograd) is what the
    measured update spends above this floor.

    The update and the floor are timed in alternating rounds and the ratio is the median of
    the rounds' ratios, so that a slow spell of the machine lands on both sides of one round
    (as the throughput pairs do) rather than on one side of the ratio.
    """
    torch.set_num_threads(threads)
    agent = filled_agent(warmup_updates=20, precision=precision)
    counter = FlopCounterMode(display=False)
    with counter:
        agent.train_step()
    flops = counter.get_total_flops()
    by_op = {str(k): int(v) for k, v in counter.get_flop_counts()['Global'].items()}
    recorder = _MatmulRecorder()
    with recorder:
        agent.train_step()
    reps = max(20, n)
    update_times, floor_times = [], []
    for _ in range(rounds):
        update_times.append(time_updates(agent, n))
        floor_times.append(sum(median_seconds(lambda: func(*inputs, **kwargs), reps)
                               for func, inputs, kwargs in recorder.calls))
    update_s, floor_s = float(np.median(update_times)), float(np.median(floor_times))
    ratio = float(np.median([u / f for u, f in zip(update_times, floor_times)]))
    rate = dominant_matmul_rate(threads, 20 * reps)  # for reference
    baselines = {}
    for algorithm in ('td3', 'ddpg') if peers else ():   # the baselines' work per update
        other = filled_agent(algorithm, transitions=300)
        for _ in range(2):  # TD3's actor runs every second update: count a pair, halve it
            other.train_step()
        pair = FlopCounterMode(display=False)
        with pair:
            other.train_step()
            other.train_step()
        baselines[algorithm] = pair.get_total_flops() // 2
    return {'threads': threads, 'precision': precision, 'flops_per_update': flops,
            'flops_by_op': by_op, 'baseline_flops_per_update': baselines,
            'matmul_calls': len(recorder.calls),
            'dominant_matmul_gflops': rate / 1e9, 'dominant_rate_floor_ms': flops / rate * 1e3,
            'floor_ms': floor_s * 1e3, 'floor_gflops': flops / floor_s / 1e9,
            'update_ms': update_s * 1e3, 'update_over_floor': ratio,
            'rounds': {'update_ms': [t * 1e3 for t in update_times],
                       'floor_ms': [t * 1e3 for t in floor_times]}}


def decision_latency(threads: int, n: int = 5000) -> dict:
    """One UCB decision in-process (M candidates, all critics, CVaR, argmax)."""
    torch.set_num_threads(threads)
    agent = filled_agent(transitions=200)
    rng = np.random.default_rng(1)
    observations = rng.normal(size=(n + 200, 8)).astype(np.float32)
    out = {}
    for explore in (True, False):
        times = []
        for i, obs in enumerate(observations):
            started = time.perf_counter()
            agent.act(obs, explore=explore)
            if i >= 200:  # warm-up excluded
                times.append(time.perf_counter() - started)
        times = np.array(times) * 1e3
        out['explore' if explore else 'deploy'] = {
            'p50_ms': float(np.percentile(times, 50)), 'p99_ms': float(np.percentile(times, 99)),
            'decisions': len(times)}
    out['threads'] = threads
    return out


def rss_bytes() -> int:
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')


def replay_memory() -> dict:
    """
    Measure the resident size of a full replay buffer.

    Resident size of a full 1e6-transition buffer with 5 masks per transition, measured in
    a fresh interpreter (a process that already freed memory would refill it unseen).
    """
    import json
    import subprocess
    import sys
    code = ('import json, sys; sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[2]); '
            'import core; print(json.dumps(core._replay_memory_here()))')
    here = os.path.dirname(os.path.abspath(__file__))
    out = subprocess.run([sys.executable, '-c', code, os.path.dirname(here), here],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _replay_memory_here() -> dict:
    before = rss_bytes()
    buffer = ReplayBuffer(1_000_000, 8, 2, 5, 0.75, rng_for(0, 'bench'))
    rng = np.random.default_rng(0)
    chunk = 100_000
    for start in range(0, buffer.capacity, chunk):  # touch every page, as a full run does
        s = slice(start, start + chunk)
        buffer.obs[s] = rng.normal(size=(chunk, 8))
        buffer.next_obs[s] = rng.normal(size=(chunk, 8))
        buffer.action[s] = rng.uniform(-1, 1, (chunk, 2))
        buffer.reward[s] = rng.normal(size=chunk)
        buffer.terminated[s] = 0.0
        buffer.truncated[s] = False
        buffer.mask[s] = rng.random((chunk, 5)) < 0.75
    buffer.size = buffer.capacity
    buffer.sample(128)
    grown = rss_bytes() - before
    return {'transitions': buffer.capacity, 'array_bytes': buffer.nbytes(),
            'rss_growth_bytes': grown, 'rss_growth_mb': grown / 1e6}
