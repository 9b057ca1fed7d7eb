# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Time from SIGINT to exit, for each node and for both setups, and whether the checkpoint was kept.

    python bench/shutdown.py      # results.json ('shutdown'), RESULTS.md section 4d

Each node runs as `ros2 run` starts it; the trainer is stopped while it learns from a paced
lander (so its checkpoint is written then), each setup through `python -m ua2mdc_ros.ros.setups`
(which stops its nodes as ros2 launch does). Run it beside the load it is meant for (for
example two training runs); the machine's CPU and load average are recorded.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def stop_time(process, timeout: float = 60.0) -> dict:
    started = time.monotonic()
    process.send_signal(signal.SIGINT)
    try:
        code = process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        code = process.wait()
    return {'seconds': time.monotonic() - started, 'exit_code': code}


def main() -> int:
    import ros_loop
    from machine import machine
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        bench = ros_loop.RosBench(Path(tmp))
        try:
            stats, sub = bench.training_stats()
            trainer, policy, bridge = bench.start_training('ckpt', '-p', 'wait_for_trainer:=true')
            monitor = bench.start('monitor')
            recorder = bench.start('recorder', '-p', 'output:=flight.mcap')
            if not bench.spin_until(lambda: bool(stats) and stats[-1][1]['updates'] > 100, 180):
                raise RuntimeError('the trainer did not start learning')
            for name, process in (('trainer_node', trainer), ('policy_node', policy),
                                  ('sim_bridge', bridge), ('monitor', monitor),
                                  ('recorder', recorder)):
                rows[name] = stop_time(process)
            rows['trainer_node']['checkpoint_written'] = (Path(tmp) / 'ckpt' /
                                                          'resume.pt').exists()
            bench.node.destroy_subscription(sub)
            for setup in ('demo', 'train'):
                runner = subprocess.Popen([sys.executable, '-m', 'ua2mdc_ros.ros.setups', setup,
                                           'episodes:=0'], cwd=tmp, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL,
                                          env=dict(os.environ, OMP_NUM_THREADS='1'))
                time.sleep(25)   # its nodes are up and flying (training) by then
                rows[f'setup {setup}'] = stop_time(runner)
            rows['setup train']['checkpoint_written'] = (
                Path(tmp) / 'trainer_checkpoints' / 'resume.pt').exists()
        finally:
            bench.close()
    results = {'machine': {**machine(), 'load_average': os.getloadavg()}, 'rows': rows}
    import report
    report.store_section(HERE / 'results.json', 'shutdown', results)
    for name, row in rows.items():
        print(f"{name}: {row['seconds']:.2f} s, exit {row['exit_code']}"
              + (f", checkpoint {row['checkpoint_written']}" if 'checkpoint_written' in row
                 else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
