# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Integration: validation through ROS with the point mass, the installed nodes as processes.

The reference is the in-process validation `train --validate-every` flies
(ua2mdc_ros.tools.validation.validate): best.pt's row of validation.csv must be what it gives
for best.pt's weights.
"""

import csv
import json
import re
import signal

import pytest

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402, I100 -- after importorskip
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from test_ros_nodes import (collect, FOLLOW, processes, ros_domain, spin_until,  # noqa: E402
                            status_of, training_stats)

pytestmark = pytest.mark.ros
FIXTURES = (processes, ros_domain)   # test_ros_nodes' fixtures, which pytest hands by name
SIZES = ('-p', 'observation_size:=5', '-p', 'action_low:=[-2, -1]', '-p', 'action_high:=[2, 3]')
VALIDATE = ('-p', 'validate_every:=3', '-p', 'validation_episodes:=4')


def start_trainer(processes, name, *args):
    return processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', 'checkpoint_dir:=ck',
                           '-p', 'publish_every_updates:=50', '-p',
                           'vehicle_namespaces:=[/point_mass]', *SIZES, *args, name=name)


def fly_point_mass(processes, node, episodes, *bridge_args, name='sim_bridge'):
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p', 'vehicle:=point_mass',
                             '-p', f'episodes:={episodes}', '-p', 'command_timeout_s:=5.0',
                             '-p', 'wait_for_trainer:=true', *bridge_args, name=name)
    assert spin_until(node, lambda: bridge.poll() is not None, 300), processes.log(name)
    assert bridge.returncode == 0, processes.log(name)


def events_of(messages):
    return [json.loads(m.data) for m in messages]


def validation_rows(folder):
    with (folder / 'validation.csv').open() as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_the_point_mass_validates_through_ros_as_train_validates(processes, ros_domain):
    """
    Validation episodes through ROS: flown, never stored, scored by the rule, resumed.

    best.pt holds the weights of the best validation, and the in-process validation of those
    weights gives its row exactly; the transitions the trainer stored are exactly the training
    episodes' steps; a restarted trainer resumes the validations where they were.
    """
    from policies.files.checkpoint import load_agent
    from ua2mdc_ros.runtime.validation_rule import Validation
    from ua2mdc_ros.tools.validation import validate
    node = ros_domain
    events, s1 = collect(node, '/point_mass/episode', String)
    training, s2 = collect(node, '/ua2mdc/training', Float32MultiArray)
    trainer = start_trainer(processes, 'trainer_first', *VALIDATE)
    processes.start('policy_node', '-r', '__ns:=/point_mass', '-p', 'mode:=explore', *FOLLOW,
                    '-p', 'algorithm:=td3', *SIZES)
    fly_point_mass(processes, node, 10)
    flown = events_of(events)
    training_steps = sum(e['steps'] for e in flown if e['event'] == 'end' and
                         'validation' not in e)
    validation_ends = [e for e in flown if e['event'] == 'end' and 'validation' in e]
    assert len(validation_ends) >= 8, processes.log('sim_bridge')   # after episodes 3 and 6
    assert {e['validation'] for e in validation_ends} >= {1, 2}
    # every training step stored, and not one validation step
    assert spin_until(node, lambda: training_stats(training).get('transitions') ==
                      training_steps, 30), (training_stats(training), training_steps)
    trainer.send_signal(signal.SIGINT)
    trainer.wait(60)
    folder = processes.tmp_path / 'ck'
    rows = validation_rows(folder)
    assert [r['episode'] for r in rows][:2] == ['3', '6'], rows
    best = [r for r in rows if r['best'] == '1'][-1]
    expected = validate(load_agent(folder / 'best.pt'), int(best['episode']), 4,
                        vehicle='point_mass')
    assert Validation(int(best['episode']), 2, expected.variable, expected.extreme).row(True) \
        == {k: (int(v) if k not in ('variable_return', 'extreme_return') else v)
            for k, v in best.items()}
    from policies.files.checkpoint import read_checkpoint
    assert read_checkpoint(folder / 'best.pt')['metadata']['best_by'].startswith(
        f"validation after training episode {best['episode']}")
    asked = [int(n) for n in re.findall(r'validation (\d+): \d+ episodes of',
                                        processes.log('trainer_first'))]
    # the restarted trainer goes on: the rows kept, the next validation after 3 more episodes
    events.clear()
    start_trainer(processes, 'trainer_second', *VALIDATE)
    assert spin_until(node, lambda: 'resumed from' in processes.log('trainer_second'), 60), \
        processes.log('trainer_second')
    kept = validation_rows(folder)
    fly_point_mass(processes, node, 4, name='sim_bridge_second')
    first_new = [e for e in events_of(events) if e['event'] == 'start' and 'validation' in e]
    assert first_new and first_new[0]['validation'] == max(asked) + 1   # no id is reused
    assert spin_until(node, lambda: len(validation_rows(folder)) > len(kept), 30)
    assert validation_rows(folder)[:len(kept)] == kept
    for sub in (s1, s2):
        node.destroy_subscription(sub)


def test_a_vehicle_that_cannot_validate_keeps_best_by_the_weaker_rule(processes, ros_domain):
    """accept_validation false: the trainer says so, asks nothing, writes no validation.csv."""
    node = ros_domain
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)
    start_trainer(processes, 'trainer_node', '-p', 'validate_every:=1')
    processes.start('policy_node', '-r', '__ns:=/point_mass', '-p', 'mode:=explore', *FOLLOW,
                    '-p', 'algorithm:=td3', *SIZES)
    fly_point_mass(processes, node, 4, '-p', 'accept_validation:=false')

    def trainer_values():
        status = status_of(diagnostics, 'ua2mdc: trainer_node')
        return {} if status is None else {kv.key: kv.value for kv in status.values}
    assert spin_until(node, lambda: trainer_values().get('transitions', '0') != '0', 30)
    assert trainer_values()['validations_requested'] == '0'
    assert '/point_mass cannot fly validation episodes' in processes.log('trainer_node')
    assert not (processes.tmp_path / 'ck' / 'validation.csv').exists()
    node.destroy_subscription(s1)
