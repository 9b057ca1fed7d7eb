# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
How much slower the pieces of an update run inside it than alone, on the same inputs.

    python bench/experiments/cache_effect.py [--algorithm ua2mdc] [--updates 200] [--output F]

Forward hooks on the four networks and step hooks on the two optimisers time each piece
inside real updates (one thread, policies.cpu settings). Then each piece is called alone,
again and again on the inputs of the last update, so that its weights and inputs stay in
cache. Inside, each piece finds its data evicted by the rest of the update (four networks,
Adam moments, gradients and activations: far more than this CPU's per-core L2), so the ratio
is the price of a cold cache.
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import time

HERE = Path(__file__).resolve().parent
# the package (the repository root) and bench/ (core, machine)
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

import core  # noqa: E402
from machine import machine  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
import torch  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--algorithm', default='ua2mdc')
    parser.add_argument('--updates', type=int, default=200)
    parser.add_argument('--output', type=Path)
    args = parser.parse_args()
    configure_cpu(1)
    agent = core.filled_agent(args.algorithm, warmup_updates=30)

    inside, last_call, handles = {}, {}, []

    def timed(name, register_pre, register_post, keep_inputs):
        started = {}

        def pre(*hook_args):
            started['t'] = time.perf_counter()

        def post(*hook_args):
            inside.setdefault(name, []).append(time.perf_counter() - started['t'])
            if keep_inputs:  # (module, inputs, output): keep what to call it with alone
                last_call[name] = (hook_args[1], torch.is_grad_enabled())

        handles.extend([register_pre(pre), register_post(post)])

    for name, net in agent.networks().items():
        timed(f'{name} forward', net.register_forward_pre_hook, net.register_forward_hook, True)
    for name, optimizer in agent.optimizers().items():
        timed(f'{name} Adam step', optimizer.register_step_pre_hook,
              optimizer.register_step_post_hook, False)
    for _ in range(args.updates):
        agent.train_step()
    for handle in handles:
        handle.remove()

    networks, optimizers = agent.networks(), agent.optimizers()
    rows = {}
    for name, times in inside.items():
        owner, piece = name.split(' ', 1)
        if piece == 'forward':
            inputs, grad_enabled = last_call[name]

            def alone(net=networks[owner], inputs=inputs, grad_enabled=grad_enabled):
                with torch.set_grad_enabled(grad_enabled):
                    net(*inputs)
        else:
            alone = optimizers[owner].step  # the gradients of the last update are still there
        alone_ms = core.median_seconds(alone, 200) * 1e3
        inside_ms = statistics.median(times) * 1e3
        rows[name] = {'inside_update_ms': inside_ms, 'alone_ms': alone_ms,
                      'inside_over_alone': inside_ms / alone_ms,
                      'calls_per_update': len(times) / args.updates}
        print(f'{name:28s} inside {inside_ms:.3f} ms, alone {alone_ms:.3f} ms '
              f'({inside_ms / alone_ms:.2f}x), {len(times) / args.updates:g} per update')
    if args.output:
        record = {'kind': 'cache_effect', 'algorithm': args.algorithm, 'threads': 1,
                  'updates': args.updates, 'rows': rows, 'machine': machine()}
        args.output.write_text(json.dumps(record, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
