# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Training through ROS against training in-process, side by side, alternating rounds.

    python bench/ros_training.py --rounds 2 --seconds 60     # results.json, RESULTS.md 4a
    python bench/ros_training.py --rounds 2 --seconds 120 --validate-every 5   # 4b
    python bench/ros_training.py --render [--validate-every 5]   # a table, from results.json

In-process: UA2-MDC in `train`'s loop (act, step, store, one update), 1 torch thread. Through
ROS: one paced lock-step sim_bridge, policy_node exploring (following the trainer), trainer_node
with one update per transition (the train setup's nodes), its updates/s read off
/ua2mdc/training. The ratio of each round is ROS updates/s over in-process steps/s of the same
round; the machine's CPU is recorded. Run on a quiet machine (pause training runs first).
Both sides train in one precision: --precision (default auto, resolved once here as `train`
and trainer_node resolve it: bf16 where the CPU has native bf16), recorded with the rounds.

With --validate-every E both sides validate every E training episodes (--validation-episodes
V, 4 by default: short, so that a window holds several): in-process as `train --validate-every`
does (the validation's time is the run's time), through ROS by the trainer's request to the
vehicle; both rates count training steps only, over a window that holds validations.
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import tempfile

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import report  # noqa: E402 -- bench/ on the path first


def in_process_rate(seconds: float, precision: str, validate_every: int = 0,
                    validation_episodes: int = 4) -> float:
    import time

    import torch
    import training
    torch.set_num_threads(1)
    runner = training.OursRunner('ua2mdc', precision=precision)
    runner.run(300)                       # past learning_starts, warm
    from ua2mdc_ros.tools.validation import validate
    started, steps, episodes = time.perf_counter(), 0, 0
    while time.perf_counter() - started < seconds:   # whole episodes, as the ROS side flies
        steps += runner.run_episode()
        episodes += 1
        if validate_every and episodes % validate_every == 0:
            state = torch.get_rng_state()   # as train does: validation leaves training alone
            validate(runner.agent, episodes, validation_episodes)
            torch.set_rng_state(state)
    return steps / (time.perf_counter() - started)


def ros_rate(seconds: float, warmup: float, precision: str, validate_every: int = 0,
             validation_episodes: int = 4) -> dict:
    import ros_loop
    with tempfile.TemporaryDirectory() as tmp:
        bench = ros_loop.RosBench(Path(tmp))
        try:
            return bench.ros_training_rate(seconds, warmup, trainer_args=(
                '-p', f'precision:={precision}', '-p', f'validate_every:={validate_every}', '-p',
                f'validation_episodes:={validation_episodes}'))
        finally:
            bench.close()


def render(results: dict) -> str:
    m = results['machine']
    every = results.get('validate_every', 0)
    validating = (f", validation of {results['validation_episodes']} episodes every {every} "
                  'training episodes on both sides') if every else ''
    lines = ['# Training through ROS against in-process training', '',
             f"`bench/ros_training.py` ({m['date']}, commit {m['git_commit']}, {m['cpu']}, "
             f"{m['cores']} cores): one paced lock-step lander, UA2-MDC, 1 update per step"
             f"{validating}, both sides in {results['precision']}; in-process and ROS rounds "
             'alternate.', '',
             *report.ros_rounds_table(results['rounds'])]
    target = 0.95 if every else 1.0
    lines += ['', f"Median ratio: {results['median_ratio']:.2f} (target >= {target})."]
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--warmup', type=float, default=20.0)
    parser.add_argument('--validate-every', type=int, default=0, metavar='E')
    parser.add_argument('--validation-episodes', type=int, default=4, metavar='V')
    parser.add_argument('--precision', default='auto', choices=('auto', 'fp32', 'bf16'))
    parser.add_argument('--render', action='store_true')
    args = parser.parse_args(argv)
    section = 'ros_validation' if args.validate_every else 'ros_training'
    if args.render:
        print(render(json.loads((HERE / 'results.json').read_text())[section]))
        return 0
    from machine import machine
    from policies.cpu import resolve_precision
    precision, why = resolve_precision(args.precision)
    print(f'ros_training: both sides train in {precision} ({why})', flush=True)
    validation = (precision, args.validate_every, args.validation_episodes)
    rounds = []
    for index in range(args.rounds):
        if index % 2 == 0:
            local = in_process_rate(args.seconds, *validation)
            ros = ros_rate(args.seconds, args.warmup, *validation)
        else:
            ros = ros_rate(args.seconds, args.warmup, *validation)
            local = in_process_rate(args.seconds, *validation)
        rounds.append({'in_process_steps_per_s': local, 'ros': ros,
                       'ratio': ros['updates_per_s'] / local})
        print(f'round {index + 1}: in-process {local:.1f} steps/s, ROS '
              f"{ros['updates_per_s']:.1f} updates/s", flush=True)
    results = {'machine': machine(), 'rounds': rounds,
               'median_ratio': statistics.median(r['ratio'] for r in rounds),
               'precision': precision, 'validate_every': args.validate_every,
               'validation_episodes': args.validation_episodes}
    report.store_section(HERE / 'results.json', section, results)
    print(render(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
