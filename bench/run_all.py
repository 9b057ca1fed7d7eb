# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Run every benchmark and write bench/results.json and bench/RESULTS.md.

    python bench/run_all.py            # the full suite (about 15 min on 2 cores)
    python bench/run_all.py --quick    # a smoke run with tiny counts (numbers meaningless)

Needs the bench extra (requirements-bench.txt) and, for the ROS rows, a colcon build sourced.
Run it on a quiet machine: nothing else should be using the cores.
"""

import argparse
import json
from pathlib import Path
import sys
import tempfile

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from machine import machine  # noqa: E402
from policies.cpu import configure_cpu, resolve_precision  # noqa: E402
import torch  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--skip-ros', action='store_true')
    parser.add_argument('--skip-training', action='store_true')
    parser.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--output', type=Path, default=HERE / 'results.json')
    parser.add_argument('--only-memory', action='store_true',
                        help='re-measure only the replay memory into an existing results file')
    args = parser.parse_args(argv)
    if args.only_memory:
        import core
        import report
        results = json.loads(args.output.read_text())
        results['replay_memory'] = core.replay_memory()
        args.output.write_text(json.dumps(results, indent=1) + '\n')
        args.output.with_name('RESULTS.md').write_text(report.render(results))
        print(f"replay memory: {results['replay_memory']}")
        return 0
    quick = args.quick
    # the same process settings for ours and the peers, which share this process
    configure_cpu(1)
    import core
    results = {'machine': machine(), 'quick': quick}
    results['machine']['process_settings'] = (
        'policies.cpu.configure_cpu (denormals flushed, freed memory kept), for ours and the '
        'peers alike')

    def log(text):
        print(text, flush=True)

    log(f"machine: {results['machine']}")
    # the machine's speed at the start and the end of the run: a slow spell shows here
    results['machine_gauge_gflops'] = {'start': core.dominant_matmul_rate(1) / 1e9}
    results['floor'] = [core.update_floor(t, n=20 if quick else 300) for t in args.threads]
    log(f"floor: {results['floor']}")
    results['decision'] = [core.decision_latency(t, n=200 if quick else 5000)
                           for t in args.threads]
    log(f"decision: {results['decision']}")
    results['replay_memory'] = core.replay_memory()
    log(f"replay memory: {results['replay_memory']}")
    if not args.skip_ros:
        from machine import machine as this_machine
        import onnx_backend
        results['onnx_backend'] = {'machine': this_machine(), **onnx_backend.measure(quick)}
        log(f"onnx backend: {results['onnx_backend']}")
        import crowd
        results['crowd'] = {'machine': this_machine(), **crowd.measure(quick)}
        log(f"crowd: {results['crowd']}")
    if not args.skip_training:
        import training
        steps = ({'default': 60, 'sb3_tqc': 30} if quick else
                 {'default': 1000, 'sb3_tqc': 300})
        results['training'] = {
            str(t): training.measure(t, rounds=1 if quick else 3, steps=steps,
                                     warmup=200 if quick else 600, log=log)
            for t in args.threads}
        results['training_steps'] = steps
    torch.set_num_threads(1)
    if not args.skip_ros:
        import ros_loop
        import ros_training
        with tempfile.TemporaryDirectory() as tmp:
            bench = ros_loop.RosBench(Path(tmp))
            try:
                # both sides in the precision `train` and trainer_node pick here (auto)
                precision, _ = resolve_precision('auto')
                ros = {'precision': precision}
                ros['in_process_ua2mdc_steps_per_s'] = ros_training.in_process_rate(
                    3 if quick else 50, precision)
                bench.start('policy_node', '-p', 'checkpoint:=none', '-p', 'follow_trainer:=true')
                ros['lockstep'] = bench.round_trips(50 if quick else 2000, 0.0)
                ros['50hz'] = bench.round_trips(25 if quick else 750, 50.0)
                ros['weights'] = bench.weight_shipping(2 if quick else 10)
                bench.stop_all()
                ros['training'] = bench.ros_training_rate(
                    10 if quick else 60, 5 if quick else 15,
                    trainer_args=('-p', f'precision:={precision}'))
                results['ros'] = ros
                log(f'ros: {ros}')
            finally:
                bench.close()
    results['machine_gauge_gflops']['end'] = core.dominant_matmul_rate(1) / 1e9
    args.output.write_text(json.dumps(results, indent=1) + '\n')
    import report
    markdown = args.output.with_name('RESULTS.md')
    markdown.write_text(report.render(results))
    log(f'wrote {args.output} and {markdown}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
