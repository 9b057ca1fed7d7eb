# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
bf16 against fp32 training (`train --precision`), side by side in one run (issue 47).

    python bench/precision.py           # measure, store in results.json, re-render RESULTS.md
    python bench/precision.py --quick   # fewer updates and steps, to try it

For UA2-MDC and TD3, fp32 and bf16, 1 and 2 threads, in alternating rounds: the median time of
one update (sampling included) and environment steps/s of the training loop (act, step, store,
one update), beside Stable-Baselines3 TD3's steps/s in the same rounds; and UA2-MDC's update
against its floor in each precision (its matmuls alone, at the shapes and dtypes the update
gives them: bench/core.py). The CPU's flags say whether bf16 is native (AVX512-BF16, AMX) or
emulated: `train --precision auto` picks bf16 only where it is native. Goals (on a CPU with
native bf16): UA2-MDC >= 0.7x SB3 TD3's steps/s, the bf16 update within 1.5x its floor.
"""

import json
from pathlib import Path
import sys

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

ALGORITHMS = ('ua2mdc', 'td3')
PRECISIONS = ('fp32', 'bf16')


def measure(quick: bool = False) -> dict:
    import torch
    from policies.cpu import configure_cpu, cpu_flags, NATIVE_BF16_FLAGS, resolve_precision
    import core
    from training import OursRunner, SB3Runner
    configure_cpu(1)
    native = sorted(cpu_flags() & set(NATIVE_BF16_FLAGS))
    auto, why = resolve_precision('auto')
    # emulated bf16 is an order of magnitude slower: fewer of its updates and steps, so the
    # run takes minutes, not hours (the rates are per update and per step either way)
    scale = 1 if native else 10
    updates = {'fp32': 60 if quick else 300, 'bf16': (60 if quick else 300) // scale}
    steps = {'fp32': 200 if quick else 1000, 'bf16': (200 if quick else 1000) // scale}
    rounds = 2 if quick else 4
    out = {'native_bf16_flags': native, 'auto_picks': auto, 'auto_reason': why,
           'updates_timed': updates, 'steps_timed': steps, 'rounds': rounds, 'threads': {}}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        agents = {(a, p): core.filled_agent(a, warmup_updates=5, precision=p)
                  for a in ALGORITHMS for p in PRECISIONS}
        runners = {(a, p): OursRunner(a) for a in ALGORITHMS for p in PRECISIONS}
        for (a, p), runner in runners.items():   # past learning_starts (in fp32: faster here)
            runner.run(300)
            runner.agent.set_precision(p)
            runner.run(max(steps[p] // 10, 5))
        peer = SB3Runner('sb3_td3')
        peer.run(300)
        update_ms = {f'{a}/{p}': [] for a in ALGORITHMS for p in PRECISIONS}
        steps_per_s = {**{f'{a}/{p}': [] for a in ALGORITHMS for p in PRECISIONS},
                       'sb3_td3': []}
        for r in range(rounds):
            order = [(a, p) for a in ALGORITHMS for p in PRECISIONS]
            if r % 2:
                order.reverse()
            for a, p in order:
                update_ms[f'{a}/{p}'].append(core.time_updates(agents[(a, p)], updates[p]) * 1e3)
                steps_per_s[f'{a}/{p}'].append(steps[p] / runners[(a, p)].run(steps[p]))
            steps_per_s['sb3_td3'].append(steps['fp32'] / peer.run(steps['fp32']))
            print(f'threads {threads} round {r}: ' + ', '.join(
                f'{k} {v[-1]:.2f} ms' for k, v in update_ms.items()), flush=True)
        medians = {k: float(np.median(v)) for k, v in steps_per_s.items()}
        out['threads'][threads] = {
            'update_ms': {k: float(np.median(v)) for k, v in update_ms.items()},
            'update_ms_rounds': update_ms,
            'steps_per_s': medians, 'steps_per_s_rounds': steps_per_s,
            'over_sb3_td3': {k: v / medians['sb3_td3'] for k, v in medians.items()
                             if k != 'sb3_td3'},
            'floor': {p: core.update_floor(threads, n=updates[p] // 3 or 10, rounds=3,
                                           precision=p, peers=False) for p in PRECISIONS}}
    return out


def main() -> int:
    from machine import machine
    import report
    section = {'machine': machine(), **measure('--quick' in sys.argv)}
    report.store_section(HERE / 'results.json', 'precision', section)
    print(json.dumps(section, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
