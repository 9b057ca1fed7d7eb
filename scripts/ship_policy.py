# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Ship UA2-MDC's validation-chosen policy: the model, its shield and alarm, its export, its logs.

    python scripts/select_policy.py --write     # first: results/selection.json
    python scripts/ship_policy.py --list        # the steps, each done or owed
    python scripts/ship_policy.py               # run what is owed, in order

The policy is the best.pt that select_policy chose for UA2-MDC on the selection episodes;
nothing here reads a test episode. Each step is skipped once its output is there, so a
shipment that was interrupted goes on where it stopped:
1. models/ua2mdc_lander.pt is the chosen best.pt, and results/shipped_training/ holds that
   run's logs and evaluations with source.json naming the run (the previous shipped policy's
   files there, its alarm's and its ONNX export are removed first: they are in git's history);
2. the uncertainty shield's threshold, calibrated on the shield's own seeds
   (ua2mdc_ros.tools.calibrate_shield);
3. the crash alarm's flights, with flight logs, into results/alarm/ua2mdc_lander/: calibration
   on the alarm's seeds (6500 / 6501) and report flights on the continuity seeds (5000 / 5001),
   500 + 500 each; the report flights' evaluation is also the shipped policy's continuity row
   (results/shipped_training/evaluation.json);
4. the alarm fitted on the calibration flights and stored in the model (scripts/fit_alarm.py);
5. models/ua2mdc_lander.onnx, exported from the model with its shield and alarm.
Then `python scripts/make_results.py` regenerates the tables and lines that name the shipped
policy.
"""

import argparse
import json
from pathlib import Path
import shutil
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'scripts'))

from policies.files.checkpoint import read_checkpoint  # noqa: E402
from policies.safety.alarm import CALIBRATION_KEY  # noqa: E402
from policies.safety.shield import THRESHOLD_KEY  # noqa: E402
from run_experiments import RUNS, SELECTION  # noqa: E402
from sim_bridge.episode_seeds import ALARM_CALIBRATION_SEED, EVALUATION_SEED  # noqa: E402

METHOD = 'ua2mdc'          # the method whose choice flies (select_policy.py)
FLIGHTS = 500              # per scenario, for the alarm's calibration and its report
RUN_FILES = ('config.json', 'episodes.csv', 'train.log', 'validation.csv',
             'evaluation_selection.json', 'evaluation_test.json', 'evaluation_test_final.json')


class Shipment:
    """Where the shipped policy and its records live (under another root in tests)."""

    def __init__(self, root: Path = ROOT, runs: Path = RUNS, selection: Path = SELECTION):
        self.runs, self.selection = runs, selection
        self.model = root / 'models' / 'ua2mdc_lander.pt'
        self.onnx = root / 'models' / 'ua2mdc_lander.onnx'
        self.training = root / 'results' / 'shipped_training'
        self.alarm = root / 'results' / 'alarm' / 'ua2mdc_lander'

    def chosen_run(self) -> str:
        """Return the run folder whose best.pt select_policy chose for UA2-MDC."""
        if not self.selection.exists():
            raise SystemExit(f'ship_policy: no {self.selection.name} yet: run '
                             'scripts/select_policy.py --write once every validated run is '
                             'scored')
        chosen = json.loads(self.selection.read_text())[METHOD]['chosen']
        if chosen is None:
            raise SystemExit(f'ship_policy: {self.selection.name} chose no {METHOD} policy')
        return chosen['run']

    def metadata(self) -> dict:
        return read_checkpoint(self.model).get('metadata', {}) if self.model.exists() else {}

    def shipped_run(self):
        source = self.training / 'source.json'
        return json.loads(source.read_text())['run'] if source.exists() else None

    def steps(self, run: str) -> list:
        """Return (name, done, command or None for this script's own copy, log) in order."""
        model, alarm = self.model, self.alarm
        flights = ['--episodes', FLIGHTS, '--extreme-episodes', FLIGHTS]
        copied = self.shipped_run() == run   # until then, what is there is another policy's
        metadata = self.metadata() if copied else {}
        return [
            ('copy the chosen policy and its logs', copied, None, None),
            ('calibrate the shield', THRESHOLD_KEY in metadata,
             ['-m', 'ua2mdc_ros.tools.calibrate_shield', model], self.training / 'shield.log'),
            ("fly the alarm's calibration flights",
             copied and (alarm / 'calibration_flights.npz').exists(),
             ['-m', 'ua2mdc_ros.tools.evaluate', model, '--seed', ALARM_CALIBRATION_SEED, *flights,
              '--flight-log', alarm / 'calibration_flights.npz',
              '--output', alarm / 'calibration_evaluation.json'], alarm / 'calibration.log'),
            ("fly the alarm's report flights",
             copied and (alarm / 'evaluation_flights.npz').exists(),
             ['-m', 'ua2mdc_ros.tools.evaluate', model, '--seed', EVALUATION_SEED, *flights,
              '--flight-log', alarm / 'evaluation_flights.npz',
              '--output', alarm / 'evaluation.json'], alarm / 'evaluation.log'),
            ('fit and store the alarm', CALIBRATION_KEY in metadata,
             [ROOT / 'scripts' / 'fit_alarm.py', model,
              '--calibration', alarm / 'calibration_flights.npz',
              '--evaluation', alarm / 'evaluation_flights.npz', '--report', alarm, '--write'],
             alarm / 'fit.log'),
            ('export to ONNX', copied and self.onnx.exists(),
             ['-m', 'ua2mdc_ros.tools.export_onnx', model, self.onnx],
             self.training / 'export.log'),
        ]

    def copy(self, run: str) -> None:
        """Step 1: the chosen best.pt becomes the model; the previous policy's files go."""
        folder = self.runs / run
        for stale in (self.training, self.alarm):
            if stale.exists():
                shutil.rmtree(stale)
        self.onnx.unlink(missing_ok=True)
        self.training.mkdir(parents=True)
        self.alarm.mkdir(parents=True)
        self.model.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(folder / 'best.pt', self.model)
        self.copy_records(run)
        # written last: it marks the step done
        (self.training / 'source.json').write_text(json.dumps(
            {'run': run, 'checkpoint': f'results/runs/{run}/best.pt',
             'chosen_by': 'scripts/select_policy.py (results/selection.json)'}, indent=1) + '\n')

    def copy_records(self, run: str) -> None:
        """Copy the run's logs and evaluations, the test ones too once they are flown."""
        for name in RUN_FILES:
            if (self.runs / run / name).exists():
                shutil.copyfile(self.runs / run / name, self.training / name)


def from_root(argument) -> str:
    """Return a path under the repository relative to it, so no log names this machine."""
    if isinstance(argument, Path) and argument.is_relative_to(ROOT):
        return str(argument.relative_to(ROOT))
    return str(argument)


def run_command(command: list, log: Path, prog: str = 'ship_policy') -> None:
    log.parent.mkdir(parents=True, exist_ok=True)
    arguments = [from_root(argument) for argument in command]   # run from ROOT
    with log.open('w') as handle:
        handle.write(f"# python {' '.join(arguments)}\n")
        handle.flush()
        done = subprocess.run([sys.executable, *arguments], cwd=ROOT, stdout=handle,
                              stderr=subprocess.STDOUT)
    if done.returncode != 0:
        raise SystemExit(f'{prog}: failed ({done.returncode}); see {log}')


def run_steps(steps, own_step, list_only: bool, prog: str = 'ship_policy') -> None:
    """
    Run what is owed of a shipment's steps, in order; list_only: say what is owed, run nothing.

    steps() -> [(name, done, command or None for own_step(), log)], read again before each
    step, so that each sees the last one's work.
    """
    for k in range(len(steps())):
        name, done, command, log = steps()[k]
        print(f"{k + 1}. {name}: {'done' if done else 'owed'}", flush=True)
        if done or list_only:
            continue
        if command is None:
            own_step()
        else:
            run_command(command, log, prog)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--list', action='store_true', help='show the steps and stop')
    args = parser.parse_args(argv)
    shipment = Shipment()
    run = shipment.chosen_run()
    print(f'ship_policy: {METHOD} chose results/runs/{run}/best.pt')
    run_steps(lambda: shipment.steps(run), lambda: shipment.copy(run), args.list)
    if not args.list:
        shipment.copy_records(run)
        shutil.copyfile(shipment.alarm / 'evaluation.json', shipment.training / 'evaluation.json')
        print('ship_policy: shipped; now python scripts/make_results.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
