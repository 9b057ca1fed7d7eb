# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Ship the crowd that scripts/crowd_search.py chose: the crowd file, its alarm, its export.

    python scripts/crowd_search.py select      # first: results/crowd/choice.json
    python scripts/ship_crowd.py --list        # the steps, each done or owed
    python scripts/ship_crowd.py               # run what is owed, in order

Nothing here reads a test episode. Each step is skipped once its output is there, so a
shipment that was interrupted goes on where it stopped:
1. models/ua2mdc_crowd.pt: the chosen members, judges and rule (ua2mdc_ros.tools.make_crowd), each
   named by its checkpoint under results/runs/;
2. the crash alarm's flights, with flight logs, into results/alarm/ua2mdc_crowd/: calibration
   on the alarm's seeds (6500 / 6501 / 6502) and report flights on the continuity seeds
   (5000 / 5001 / 5002), 500 per scenario, the heavy lander's too: the crowd crashes too rarely
   in wind alone (3 crashes in its first 1000 calibration flights) to fit an alarm on;
3. the alarm fitted on the calibration flights and stored in the crowd file
   (scripts/fit_alarm.py; its report adds the members' spread as a raw signal beside the
   critics' epistemic spread);
4. models/ua2mdc_crowd.onnx, exported from the crowd file with its alarm.
The single policy's files (models/ua2mdc_lander.*, scripts/ship_policy.py) stay as they are.
"""

import argparse
import json
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'scripts'))

from policies.files.checkpoint import read_checkpoint  # noqa: E402
from policies.safety.alarm import CALIBRATION_KEY  # noqa: E402
from ship_policy import FLIGHTS, run_steps  # noqa: E402
from sim_bridge.episode_seeds import ALARM_CALIBRATION_SEED, EVALUATION_SEED  # noqa: E402

CHOICE = ROOT / 'results' / 'crowd' / 'choice.json'
MODEL = ROOT / 'models' / 'ua2mdc_crowd.pt'
ONNX = ROOT / 'models' / 'ua2mdc_crowd.onnx'
ALARM = ROOT / 'results' / 'alarm' / 'ua2mdc_crowd'
CHOSEN_BY = 'scripts/crowd_search.py (results/crowd/choice.json)'


def chosen_job() -> dict:
    if not CHOICE.exists():
        raise SystemExit('ship_crowd: no results/crowd/choice.json yet: run '
                         'scripts/crowd_search.py select')
    return json.loads(CHOICE.read_text())['chosen_job']


def built_from(job: dict) -> bool:
    """Whether MODEL holds the chosen job's members, judges and rule."""
    if not MODEL.exists():
        return False
    crowd = read_checkpoint(MODEL)
    return ([s['name'] for s in crowd['sources']['members']] == job['members'] and
            [s['name'] for s in crowd['sources']['judges']] == job['judges'] and
            crowd['rule'] == job['rule'])


def build(job: dict) -> None:
    """Step 1: the crowd file, from the chosen job's files (paths relative to the checkout)."""
    from policies.safety.crowd import CrowdRule
    from ua2mdc_ros.tools.make_crowd import build_crowd, save_crowd
    for stale in (ONNX, *ALARM.glob('*')):
        stale.unlink(missing_ok=True)   # another crowd's: in git's history
    crowd = build_crowd([Path(p) for p in job['members']], [Path(p) for p in job['judges']],
                        CrowdRule(**job['rule']))
    save_crowd(crowd, MODEL, {'chosen_by': CHOSEN_BY})


HEAVY_ONLY = ['--episodes', 0, '--extreme-episodes', 0, '--heavy-episodes', FLIGHTS]


def fitted(metadata: dict) -> bool:
    """Whether the alarm step ran: its calibration is stored, or its report says why not."""
    report = ALARM / 'report.json'
    return CALIBRATION_KEY in metadata or \
        (report.exists() and json.loads(report.read_text()).get('not_fitted') is not None)


def exported_with(metadata: dict) -> bool:
    """Whether ONNX is there and carries the crowd file's crash alarm (or, like it, none)."""
    if not ONNX.exists():
        return False
    from policies.safety.alarm import calibration_from_metadata
    from ua2mdc_ros.runtime.onnx_policy import OnnxPolicy
    return OnnxPolicy(ONNX).alarm == calibration_from_metadata(metadata)


def steps(job: dict) -> list:
    """Return (name, done, command or None for build(), log) in order."""
    flights = ['--episodes', FLIGHTS, '--extreme-episodes', FLIGHTS]
    built = built_from(job)
    metadata = read_checkpoint(MODEL).get('metadata', {}) if built else {}
    return [
        ('build the crowd file', built, None, None),
        ("fly the alarm's calibration flights",
         built and (ALARM / 'calibration_flights.npz').exists(),
         ['-m', 'ua2mdc_ros.tools.evaluate', MODEL, '--seed', ALARM_CALIBRATION_SEED, *flights,
          '--flight-log', ALARM / 'calibration_flights.npz',
          '--output', ALARM / 'calibration_evaluation.json'], ALARM / 'calibration.log'),
        ("fly the alarm's report flights", built and (ALARM / 'evaluation_flights.npz').exists(),
         ['-m', 'ua2mdc_ros.tools.evaluate', MODEL, '--seed', EVALUATION_SEED, *flights,
          '--flight-log', ALARM / 'evaluation_flights.npz',
          '--output', ALARM / 'evaluation.json'], ALARM / 'evaluation.log'),
        *[(f"fly the alarm's heavy {kind} flights",
           built and (ALARM / f'{kind}_heavy_flights.npz').exists(),
           ['-m', 'ua2mdc_ros.tools.evaluate', MODEL, '--seed', seed, *HEAVY_ONLY,
            '--flight-log', ALARM / f'{kind}_heavy_flights.npz',
            '--output', ALARM / f'{kind}_heavy_evaluation.json'], ALARM / f'{kind}_heavy.log')
          for kind, seed in (('calibration', ALARM_CALIBRATION_SEED),
                             ('evaluation', EVALUATION_SEED))],
        ('fit and store the alarm', fitted(metadata),
         [ROOT / 'scripts' / 'fit_alarm.py', MODEL,
          '--calibration', ALARM / 'calibration_flights.npz',
          ALARM / 'calibration_heavy_flights.npz',
          '--evaluation', ALARM / 'evaluation_flights.npz', ALARM / 'evaluation_heavy_flights.npz',
          '--report', ALARM, '--write'], ALARM / 'fit.log'),
        ('export to ONNX', built and exported_with(metadata),
         ['-m', 'ua2mdc_ros.tools.export_onnx', MODEL, ONNX], ALARM / 'export.log'),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--list', action='store_true', help='show the steps and stop')
    args = parser.parse_args(argv)
    job = chosen_job()
    print(f"ship_crowd: {len(job['members'])} members, {len(job['judges'])} judges, rule "
          f"{job['rule']['name']}")
    run_steps(lambda: steps(job), lambda: build(job), args.list, 'ship_crowd')
    if not args.list:
        print('ship_crowd: shipped; now python scripts/make_results.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
