# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Shipping puts the validation-chosen best.pt in models/ and owes its shield, alarm and export."""

import json

from conftest import load_script
from policies import make_agent
from policies.config import UA2MDCConfig
from policies.files.checkpoint import POLICY_NETWORKS, save_checkpoint
from policies.safety.shield import THRESHOLD_KEY
import pytest
from ua2mdc_ros.tools import calibrate_shield as calibration

RUN = 'ua2mdc_alpha0.1_val_seed3'


@pytest.fixture
def shipment(tmp_path):
    """Make a chosen run (a small UA2-MDC best.pt and its logs) and a shipped policy."""
    ship = load_script('ship_policy')
    run = tmp_path / 'results' / 'runs' / RUN
    run.mkdir(parents=True)
    config = UA2MDCConfig(hidden_sizes=(16,), num_quantiles=4, buffer_size=10)
    agent = make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0], config, seed=0)
    save_checkpoint(run / 'best.pt', agent, {'seed': 3}, networks=POLICY_NETWORKS)
    for name in ('config.json', 'episodes.csv', 'validation.csv', 'evaluation_selection.json'):
        (run / name).write_text(f'{name} of {RUN}\n')
    selection = tmp_path / 'results' / 'selection.json'
    selection.write_text(json.dumps({'ua2mdc': {'chosen': {'seed': 3, 'run': RUN}}}))
    old = {'model': tmp_path / 'models' / 'ua2mdc_lander.pt',
           'onnx': tmp_path / 'models' / 'ua2mdc_lander.onnx',
           'training': tmp_path / 'results' / 'shipped_training' / 'final.pt',
           'alarm': tmp_path / 'results' / 'alarm' / 'ua2mdc_lander' / 'report.json'}
    for path in old.values():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b'the previous shipped policy')
    # the previous model has its shield calibrated: that is no step done for the new one
    save_checkpoint(old['model'], agent, {THRESHOLD_KEY: 0.5})
    return ship.Shipment(tmp_path, tmp_path / 'results' / 'runs', selection), run, old


def test_the_chosen_best_pt_and_its_logs_replace_the_shipped_policy(shipment):
    shipping, run, old = shipment
    assert shipping.chosen_run() == RUN
    steps = shipping.steps(RUN)
    assert [done for _, done, _, _ in steps] == [False] * 6
    shipping.copy(RUN)
    assert shipping.model.read_bytes() == (run / 'best.pt').read_bytes()
    assert (shipping.training / 'validation.csv').read_text() == f'validation.csv of {RUN}\n'
    assert not (shipping.training / 'train.log').exists()      # the run had none: none copied
    assert not any(path.exists() for key, path in old.items() if key != 'model')
    assert json.loads((shipping.training / 'source.json').read_text())['run'] == RUN
    assert [done for _, done, _, _ in shipping.steps(RUN)] == [True] + [False] * 5


def test_each_later_step_is_owed_until_its_output_is_there(shipment):
    shipping, _, _ = shipment
    shipping.copy(RUN)
    _, _, shield, _ = shipping.steps(RUN)[1]
    assert shield[:2] == ['-m', 'ua2mdc_ros.tools.calibrate_shield']
    calibration.main([str(shipping.model), '--episodes', '2'])    # the step, in small
    assert THRESHOLD_KEY in shipping.metadata()
    steps = shipping.steps(RUN)
    assert [done for _, done, _, _ in steps] == [True, True, False, False, False, False]
    (_, _, calibrate, _), (_, _, report, _) = steps[2], steps[3]
    # the alarm is fitted on its own seeds and reported on the continuity seeds, 500 + 500
    assert calibrate[calibrate.index('--seed') + 1] == 6500
    assert report[report.index('--seed') + 1] == 5000
    for command in (calibrate, report):
        assert command[command.index('--episodes') + 1] == 500
        assert command[command.index('--extreme-episodes') + 1] == 500
    (shipping.alarm / 'calibration_flights.npz').write_bytes(b'')
    assert [done for _, done, _, _ in shipping.steps(RUN)][2:4] == [True, False]


def test_without_a_selection_nothing_is_shipped(shipment, tmp_path):
    shipping, _, old = shipment
    shipping.selection.unlink()
    with pytest.raises(SystemExit, match='select_policy.py --write'):
        shipping.chosen_run()
    assert old['training'].read_bytes() == b'the previous shipped policy'


def test_test_episodes_flown_after_shipping_move_in_with_the_logs(shipment):
    shipping, run, _ = shipment
    shipping.copy(RUN)
    assert not (shipping.training / 'evaluation_test.json').exists()
    (run / 'evaluation_test.json').write_text('flown after the choice\n')
    shipping.copy_records(RUN)
    assert (shipping.training / 'evaluation_test.json').read_text() == \
        'flown after the choice\n'


def test_commands_name_repository_paths_relative_to_it(tmp_path):
    """A step's command and log name models/..., not the folder the repository sits in."""
    ship = load_script('ship_policy')
    log = tmp_path / 'step.log'
    script = 'import sys, pathlib; print(sys.argv[1], pathlib.Path(sys.argv[1]).is_file())'
    ship.run_command(['-c', script, ship.ROOT / 'package.xml', tmp_path / 'outside'], log)
    header, printed = log.read_text().splitlines()
    assert str(ship.ROOT) not in header and ' package.xml ' in header
    assert header.endswith(str(tmp_path / 'outside'))   # outside the repository: kept whole
    assert printed == 'package.xml True'   # the command runs from the repository root
