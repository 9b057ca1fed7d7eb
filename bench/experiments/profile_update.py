# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Where one update's time goes.

torch.profiler over updates of a filled agent, self time grouped by kind of op.

    python bench/experiments/profile_update.py [--algorithm ua2mdc] [--updates 100]
        [--precision fp32|bf16] [--output F]

Prints the top ops and the grouped shares; --output writes them as a record that
bench/report.py renders (bench/experiments/records/).
"""

import argparse
from collections import defaultdict
import json
from pathlib import Path
import sys

HERE = Path(__file__).resolve().parent
# the package (the repository root) and bench/ (core, machine)
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

import core  # noqa: E402
from machine import machine  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from torch.profiler import profile, ProfilerActivity  # noqa: E402

GROUPS = (
    ('matmul', ('aten::mm', 'aten::bmm', 'aten::addmm', 'aten::baddbmm')),
    ('Adam', ('aten::_fused_adam_', 'Optimizer.step', 'Optimizer.zero_grad',
              'aten::_foreach_add_')),
    ('target soft update', ('aten::lerp_', 'aten::_foreach_lerp_')),
    ('quantile loss (compiled kernel)', ('CompiledFxGraph', 'Torch-Compiled Region',
                                         'TorchDynamo', 'CompiledFunction')),
    ('ReLU forward / backward', ('aten::clamp_min', 'aten::threshold_backward', 'aten::relu')),
    ('other elementwise and copies', ('aten::mul', 'aten::add', 'aten::sub', 'aten::div',
                                      'aten::copy_', 'aten::sum', 'aten::mean', 'aten::tanh',
                                      'aten::sign', 'aten::abs', 'aten::sqrt', 'aten::normal_',
                                      'aten::addcmul', 'aten::outer', 'aten::cat',
                                      'aten::clamp', 'aten::neg', 'aten::fill_',
                                      'aten::_to_copy', 'aten::tanh_backward', 'aten::where')),
)


def group_of(name: str) -> str:
    """
    Name the op group an op belongs to.

    The first group with a pattern inside the op's name (groups are tried in order, so
    aten::addmm is a matmul before aten::add can claim it).
    """
    for group, patterns in GROUPS:
        if any(pattern in name for pattern in patterns):
            return group
    return 'dispatch, autograd, views, Python'


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--algorithm', default='ua2mdc')
    parser.add_argument('--updates', type=int, default=100)
    parser.add_argument('--precision', default='fp32', choices=('fp32', 'bf16'))
    parser.add_argument('--output', type=Path)
    args = parser.parse_args()
    configure_cpu(1)
    agent = core.filled_agent(args.algorithm, warmup_updates=50, precision=args.precision)
    update_ms = core.time_updates(agent, 200) * 1e3
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.updates):
            agent.train_step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    groups = defaultdict(float)
    for e in events:
        groups[group_of(e.key)] += e.self_cpu_time_total
    top = sorted(events, key=lambda e: -e.self_cpu_time_total)[:15]
    print(prof.key_averages().table(sort_by='self_cpu_time_total', row_limit=15))
    shares = {g: {'ms_per_update': t / args.updates / 1e3, 'share': t / total}
              for g, t in sorted(groups.items(), key=lambda kv: -kv[1])}
    for g, v in shares.items():
        print(f"{g:40s} {v['ms_per_update']:6.2f} ms  {v['share']:6.1%}")
    record = {'kind': 'profile', 'algorithm': args.algorithm, 'updates': args.updates,
              'precision': args.precision,
              'update_ms_unprofiled': update_ms,
              'profiled_ms_per_update': total / args.updates / 1e3, 'groups': shares,
              'top_ops': [{'op': e.key, 'calls_per_update': e.count / args.updates,
                           'ms_per_update': e.self_cpu_time_total / args.updates / 1e3}
                          for e in top],
              'machine': machine()}
    if args.output:
        args.output.write_text(json.dumps(record, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
