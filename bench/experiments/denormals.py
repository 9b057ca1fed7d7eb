# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Update time from a long run's real training state, with and without denormals flushed.

    python bench/experiments/denormals.py RUN_FOLDER/resume.pt [--rounds 4] [--output FILE.json]

A fresh agent (what bench/run_all.py times) has no denormal floats; a long run does: Adam's
moment estimates of weights whose gradient stays zero decay into the denormal range. This loads
a run's resume.pt (weights, optimisers, replay memory), counts the denormal values in it, and
times updates in alternating fresh interpreters with `torch.set_flush_denormal` off and on.
"""

import argparse
import json
from pathlib import Path
import statistics
import subprocess
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # bench/: machine
from machine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

RUN = r"""
import json, sys, torch
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + '/bench')
torch.set_num_threads(1)
torch.set_flush_denormal(sys.argv[3] == 'flush')
from core import median_seconds
from policies.files.checkpoint import load_resume_state
agent, _ = load_resume_state(sys.argv[2], 0)
print(json.dumps({'update_ms': median_seconds(agent.train_step, 100) * 1e3,
                  'critic_adam_ms': median_seconds(agent.critic_optimizer.step, 100) * 1e3}))
"""


def count_denormals(path: Path) -> dict:
    import torch
    sys.path.insert(0, str(ROOT))
    from policies.files.checkpoint import read_resume_state
    state = read_resume_state(path)
    counts = {'values': 0, 'denormal': 0}

    def walk(obj):
        if isinstance(obj, torch.Tensor) and obj.dtype == torch.float32:
            counts['values'] += obj.numel()
            tiny = torch.finfo(torch.float32).tiny
            counts['denormal'] += int(((obj != 0) & (obj.abs() < tiny)).sum())
        elif isinstance(obj, dict):
            for value in obj.values():
                walk(value)
        elif isinstance(obj, (list, tuple)):
            for value in obj:
                walk(value)
    walk(state.get('training', {}).get('optimizers', {}))
    return counts


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('resume', type=Path)
    parser.add_argument('--rounds', type=int, default=4)
    parser.add_argument('--output', type=Path, help='write the record here (records/)')
    args = parser.parse_args()
    times = {'keep': [], 'flush': []}
    for r in range(args.rounds):
        for mode in (('keep', 'flush') if r % 2 == 0 else ('flush', 'keep')):
            out = subprocess.run([sys.executable, '-c', RUN, str(ROOT), str(args.resume), mode],
                                 capture_output=True, text=True, check=True)
            times[mode].append(json.loads(out.stdout.strip().splitlines()[-1]))
    result = {'kind': 'denormals', 'resume': str(args.resume),
              'optimizer_state': count_denormals(args.resume), 'machine': machine()}
    for mode, rows in times.items():
        result[mode] = {key: statistics.median(row[key] for row in rows) for key in rows[0]}
    result['update_speedup'] = result['keep']['update_ms'] / result['flush']['update_ms']
    print(json.dumps(result, indent=1))
    if args.output:
        args.output.write_text(json.dumps(result, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
