# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Integration: validation through ROS with the point mass, the installed nodes as processes.

The reference is the in-process validation `train --validate-every` flies
(ua2mdc_ros.tools.validation.validate): best.pt's row of validation.csv must be what it gives
for best.pt's weights, and `choose_policy --vehicle`'s scores what it gives on the selection
episodes.
"""

import csv
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402, I100 -- after importorskip
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from test_ros_nodes import (collect, executable_dir, FOLLOW, processes,  # noqa: E402
                            ros_domain, spin_until, status_of, training_stats)

pytestmark = pytest.mark.ros
FIXTURES = (processes, ros_domain)   # test_ros_nodes' fixtures, which pytest hands by name
SIZES = ('-p', 'observation_size:=5', '-p', 'action_low:=[-2, -1]', '-p', 'action_high:=[2, 3]')
VALIDATE = ('-p', 'validate_every:=3', '-p', 'validation_episodes:=4')
POLICY = ('-r', '__ns:=/point_mass', '-p', 'mode:=explore', *FOLLOW, '-p', 'algorithm:=td3',
          *SIZES)


def start_trainer(processes, name, *args):
    return processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', 'checkpoint_dir:=ck',
                           '-p', 'publish_every_updates:=50', '-p',
                           'vehicle_namespaces:=[/point_mass]', *SIZES, *args, name=name)


def fly_point_mass(processes, node, heard_by, episodes, *bridge_args, name='sim_bridge'):
    """
    Fly `episodes` of the point mass under a policy of its own, stopped once the bridge ends.

    The bridge waits for a policy, and the policy starts only once `heard_by`, this node's
    reader of the episode events, has matched the bridge: so this node hears every event from
    the first on, however long discovery takes on a busy machine. None: nothing to wait for.
    """
    if heard_by is not None:   # an earlier bridge's writer gone first, so the count is this one's
        assert spin_until(node, lambda: heard_by.get_publisher_count() == 0, 10)
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p', 'vehicle:=point_mass',
                             '-p', f'episodes:={episodes}', '-p', 'command_timeout_s:=5.0',
                             '-p', 'wait_for_trainer:=true', *bridge_args, name=name)
    if heard_by is not None:
        assert spin_until(node, lambda: heard_by.get_publisher_count() > 0, 60), \
            processes.log(name)
    policy = processes.start('policy_node', *POLICY, name=f'policy_of_{name}')
    assert spin_until(node, lambda: bridge.poll() is not None, 300), processes.log(name)
    assert bridge.returncode == 0, processes.log(name)
    policy.send_signal(signal.SIGINT)
    assert policy.wait(30) == 0, processes.log(f'policy_of_{name}')


def events_of(messages):
    return [json.loads(m.data) for m in messages]


def validation_ends(messages):
    """Count the validation (or selection) episodes these episode events say were flown."""
    return sum(e['event'] == 'end' and 'validation' in e for e in events_of(messages))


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
    fly_point_mass(processes, node, s1, 10)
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
    fly_point_mass(processes, node, s1, 4, name='sim_bridge_second')
    first_new = [e for e in events_of(events) if e['event'] == 'start' and 'validation' in e]
    assert first_new and first_new[0]['validation'] == max(asked) + 1   # no id is reused
    assert spin_until(node, lambda: len(validation_rows(folder)) > len(kept), 30)
    assert validation_rows(folder)[:len(kept)] == kept
    for sub in (s1, s2):
        node.destroy_subscription(sub)


def test_a_validation_due_at_the_last_episode_is_flown_and_a_last_without_one_released(
        processes, ros_domain):
    """The vehicle awaits the trainer's word after its last episode: a validation, or stop."""
    node = ros_domain
    events, s1 = collect(node, '/point_mass/episode', String)
    start_trainer(processes, 'trainer_node', *VALIDATE)
    # a monitor waiting for those 3 landings (as the train setup's, which ends the setup)
    monitor = processes.start('monitor', '-r', '__ns:=/point_mass', '-p', 'episodes:=3')
    assert spin_until(node, lambda: 'monitor' in {
        r.node_name for r in node.get_subscriptions_info_by_topic('/point_mass/episode')}, 60)
    fly_point_mass(processes, node, s1, 3)             # due after episode 3, its last
    assert spin_until(node, lambda: events_of(events)[-1:] and
                      events_of(events)[-1]['event'] == 'stop', 10)
    flown = events_of(events)
    last = [e for e in flown if e.get('last')]
    assert [e['episode'] for e in last] == [3], processes.log('sim_bridge')
    assert sum(e['event'] == 'end' and e.get('validation') == 1 for e in flown) == 4
    assert flown[-1]['reason'] == 'episodes done'
    assert spin_until(node, lambda: (processes.tmp_path / 'ck' / 'validation.csv').exists() and
                      [r['episode'] for r in validation_rows(processes.tmp_path / 'ck')] ==
                      ['3'], 30), processes.log('trainer_node')
    # the monitor ended with the vehicle's stop, after the validation, not at its third landing
    assert spin_until(node, lambda: monitor.poll() is not None, 30) and monitor.returncode == 0
    said = processes.log('monitor')
    assert said.index('validation 1 episode 4/4') < said.index('summary of 3 landings'), said
    events.clear()
    fly_point_mass(processes, node, s1, 2, name='sim_bridge_second')   # episodes 4, 5: none due
    assert spin_until(node, lambda: events_of(events)[-1:] and
                      events_of(events)[-1]['event'] == 'stop', 10), \
        (events_of(events), processes.log('sim_bridge_second'), processes.log('trainer_node'))
    flown = events_of(events)
    assert [e['episode'] for e in flown if e.get('last')] == [2]
    assert not any('validation' in e for e in flown)
    assert flown[-1]['reason'] == 'no validation due after its last episode', flown[-1]
    node.destroy_subscription(s1)


def test_a_validation_a_stopped_trainer_cut_short_is_flown_after_its_restart(processes,
                                                                             ros_domain):
    """
    The trainer stops while its vehicle is gone mid-validation; restarted, it asks again.

    The vehicle is killed (no stop event) after the first validation episode begins, so the
    validation is still in the air when the trainer stops. The restarted trainer asks for it at
    its first training episode's end, and validation.csv gets the row of training episode 3.
    """
    node = ros_domain
    events, s1 = collect(node, '/point_mass/episode', String)
    validate = ('-p', 'validate_every:=3', '-p', 'validation_episodes:=20')
    trainer = start_trainer(processes, 'trainer_first', *validate)
    policy = processes.start('policy_node', *POLICY)
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p', 'vehicle:=point_mass',
                             '-p', 'episodes:=10', '-p', 'wait_for_trainer:=true')
    assert spin_until(node, lambda: any(e['event'] == 'start' and 'validation' in e
                                        for e in events_of(events)), 120), \
        processes.log('sim_bridge')
    bridge.kill()
    bridge.wait(30)
    policy.send_signal(signal.SIGINT)
    policy.wait(30)
    assert spin_until(node, lambda: 'validation 1: 20 episodes of /point_mass' in
                      processes.log('trainer_first'), 30), processes.log('trainer_first')
    trainer.send_signal(signal.SIGINT)
    assert trainer.wait(60) == 0, processes.log('trainer_first')
    folder = processes.tmp_path / 'ck'
    assert not (folder / 'validation.csv').exists() or validation_rows(folder) == []
    start_trainer(processes, 'trainer_second', *validate)
    assert spin_until(node, lambda: 'cut the validation after training episode 3 short' in
                      processes.log('trainer_second'), 60), processes.log('trainer_second')
    # the killed bridge's writer lingers on the graph until its lease ends: no events are read
    fly_point_mass(processes, node, None, 3, name='sim_bridge_second')
    assert spin_until(node, lambda: (folder / 'validation.csv').exists() and
                      len(validation_rows(folder)) == 1, 30), processes.log('trainer_second')
    assert validation_rows(folder)[0]['episode'] == '3'
    assert 'validation 2: 20 episodes of /point_mass' in processes.log('trainer_second')
    node.destroy_subscription(s1)


def test_a_vehicle_that_cannot_validate_keeps_best_by_the_weaker_rule(processes, ros_domain):
    """accept_validation false: the trainer says so, asks nothing, writes no validation.csv."""
    node = ros_domain
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)
    _, s2 = collect(node, '/point_mass/episode', String)
    start_trainer(processes, 'trainer_node', '-p', 'validate_every:=1')
    fly_point_mass(processes, node, s2, 4, '-p', 'accept_validation:=false')

    def trainer_values():
        status = status_of(diagnostics, 'ua2mdc: trainer_node')
        return {} if status is None else {kv.key: kv.value for kv in status.values}
    assert spin_until(node, lambda: trainer_values().get('transitions', '0') != '0', 30)
    assert trainer_values()['validations_requested'] == '0'
    assert '/point_mass cannot fly validation episodes' in processes.log('trainer_node')
    assert not (processes.tmp_path / 'ck' / 'validation.csv').exists()
    for sub in (s1, s2):
        node.destroy_subscription(sub)


def choose_policy(processes, *arguments, spin=None):
    """
    Run the installed choose_policy to its end; -> (exit code, what it printed).

    `spin`, a test node, is spun meanwhile, so that it takes what it collects as it arrives
    rather than all at once from its reader's queue (at most 1000 deep) after the run.
    """
    with (processes.tmp_path / 'choose_policy.log').open('w+') as log:
        tool = subprocess.Popen([str(executable_dir() / 'choose_policy'), *arguments],
                                stdout=log, stderr=subprocess.STDOUT, text=True,
                                cwd=processes.tmp_path, env=dict(os.environ, OMP_NUM_THREADS='1'))
        if spin is not None:
            spin_until(spin, lambda: tool.poll() is not None, 300)
        try:
            tool.wait(300)
        except subprocess.TimeoutExpired:
            tool.kill()
            tool.wait()
        log.seek(0)
        return tool.returncode, log.read()


def fresh_candidates(folder, seeds, observation_size=5, low=(-2, -1), high=(2, 3)):
    """Write fresh TD3 policies (the point mass's sizes by default), one per seed; -> paths."""
    from policies.files.checkpoint import make_agent, save_checkpoint
    paths = []
    for seed in seeds:
        paths.append(folder / f'candidate{seed}.pt')
        save_checkpoint(paths[-1], make_agent('td3', observation_size, list(low), list(high),
                                              seed=seed), {'seed': seed})
    return paths


def test_choose_policy_flies_each_candidate_on_the_vehicle_as_in_process(processes, ros_domain):
    """
    choose_policy --vehicle: each candidate flies the vehicle's selection episodes as its policy.

    Scored as the same weights score on the same episodes in this process; the episodes flown
    are the selection seeds', 3 of each scenario per candidate; untrained weights never land, so
    none is chosen (exit 1).
    """
    from policies.files.checkpoint import load_agent
    from sim_bridge.episode_seeds import episode_seed, SELECTION_SEED
    from ua2mdc_ros.tools.validation import validate
    node = ros_domain
    events, s1 = collect(node, '/point_mass/episode', String)
    candidates = fresh_candidates(processes.tmp_path, (1, 2))
    processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p', 'vehicle:=point_mass')
    # every event it sends from the first on reaches this node's reader
    assert spin_until(node, lambda: s1.get_publisher_count() > 0, 60), processes.log('sim_bridge')
    code, output = choose_policy(processes, *map(str, candidates), '--vehicle', '/point_mass',
                                 '--episodes', '3', spin=node)
    assert code == 1 and 'none chosen' in output, output
    selection = json.loads((processes.tmp_path / 'selection.json').read_text())
    assert selection['ranking'] == [] and selection['vehicle'] == '/point_mass'
    for candidate, path in zip(selection['not_landing'], candidates):
        assert candidate['checkpoint'] == str(path)
        expected = validate(load_agent(path), 0, 6, seed=SELECTION_SEED, vehicle='point_mass')
        assert candidate['score'] == {
            'crashes': expected.crashes, 'successes': expected.successes, 'episodes': 6,
            'mean_return': pytest.approx(
                (expected.variable.mean_return + expected.extreme.mean_return) / 2),
            'least_success_rate': min(expected.variable.successes,
                                      expected.extreme.successes) / 3}
    asked = [('variable', episode_seed(SELECTION_SEED, i)) for i in range(3)] + \
        [('extreme', episode_seed(SELECTION_SEED + 1, i)) for i in range(3)]
    assert spin_until(node, lambda: validation_ends(events) >= 12, 10) and \
        validation_ends(events) == 12, f'{validation_ends(events)} flown:\n{output}'
    flown = [(e['scenario'], e['seed']) for e in events_of(events)
             if e['event'] == 'start' and 'validation' in e]
    assert flown == 2 * asked
    node.destroy_subscription(s1)


def test_choose_policy_refuses_a_vehicle_it_cannot_select_on_in_one_line(processes, ros_domain):
    """A vehicle that cannot fly selection episodes, or that a policy commands already."""
    candidates = fresh_candidates(processes.tmp_path, (1,))
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p',
                             'vehicle:=point_mass', '-p', 'accept_validation:=false')
    code, output = choose_policy(processes, str(candidates[0]), '--vehicle', '/point_mass')
    assert code == 2, output
    assert output.strip().splitlines()[-1] == (
        'choose_policy: the vehicle at /point_mass cannot fly selection episodes: its start '
        'events do not say "can_validate": true (README "Your own vehicle")')
    bridge.send_signal(signal.SIGINT)
    bridge.wait(30)
    processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p', 'vehicle:=point_mass',
                    name='sim_bridge_second')
    processes.start('policy_node', '-r', '__ns:=/point_mass', '-p', 'checkpoint:=none',
                    '-p', 'algorithm:=td3', *SIZES)
    decisions, s1 = collect(ros_domain, '/point_mass/uncertainty', Float32MultiArray)
    assert spin_until(ros_domain, lambda: len(decisions) > 0, 60), \
        processes.log('policy_node')   # the rival flies the vehicle
    ros_domain.destroy_subscription(s1)
    # refused at the start, or at the first flight's end if discovery shows the rival only then
    code, output = choose_policy(processes, str(candidates[0]), '--vehicle', '/point_mass',
                                 '--episodes', '3')
    assert code == 2 and output.strip().splitlines()[-1:] == [
        'choose_policy: another policy commands /point_mass (1 more writer on '
        '/point_mass/command): stop it first, each candidate flies as its policy'], output


def test_choose_policy_selects_on_the_minimal_vehicle_of_the_guide(processes, ros_domain):
    """The README's own vehicle flies each candidate's selection episodes on request."""
    from sim_bridge.episode_seeds import episode_seed, SELECTION_SEED
    node = ros_domain
    events, s1 = collect(node, '/cart/episode', String)
    candidates = fresh_candidates(processes.tmp_path, (1, 2), 2, (-2,), (2,))
    example = Path(__file__).resolve().parents[1] / 'examples' / 'minimal_vehicle.py'
    processes.start('', '-r', '__ns:=/cart', '-p', 'episodes:=1000', name='cart',
                    command=[sys.executable, str(example)])
    # every event it sends from the first on reaches this node's reader
    assert spin_until(node, lambda: s1.get_publisher_count() > 0, 60), processes.log('cart')
    code, output = choose_policy(processes, *map(str, candidates), '--vehicle', '/cart',
                                 '--episodes', '2', spin=node)
    assert code in (0, 1), output            # chosen, or none lands: both are answers
    selection = json.loads((processes.tmp_path / 'selection.json').read_text())
    scored = selection['ranking'] + selection['not_landing']
    assert sorted(c['checkpoint'] for c in scored) == sorted(map(str, candidates))
    assert all(c['score']['episodes'] == 4 for c in scored)
    assert spin_until(node, lambda: validation_ends(events) >= 8, 10) and \
        validation_ends(events) == 8, \
        f'{validation_ends(events)} flown:\n{output}\n{processes.log("cart")}'
    flown = [e['seed'] for e in events_of(events) if e['event'] == 'start' and 'validation' in e]
    assert flown == 2 * [episode_seed(SELECTION_SEED + k, i) for k in (0, 1) for i in range(2)]
    node.destroy_subscription(s1)


@pytest.mark.slow
def test_choose_policy_through_ros_on_the_lander_is_choose_policy_in_process(processes,
                                                                             ros_domain):
    """The lander's sim_bridge flies a validated best.pt's selection as `evaluate` flies it."""
    from policies.files.checkpoint import read_checkpoint
    from ua2mdc_ros.tools.choose_policy import in_process_scores
    best = Path(__file__).resolve().parents[1] / 'results' / 'runs' / \
        'ua2mdc_alpha0.1_val_seed3' / 'best.pt'
    processes.start('sim_bridge', '-r', '__ns:=/lander')
    code, output = choose_policy(processes, str(best), '--vehicle', '/lander', '--episodes', '2')
    assert code == 0 and f'chose {best}' in output, output
    chosen = json.loads((processes.tmp_path / 'selection.json').read_text())['chosen']
    expected = in_process_scores([best], [read_checkpoint(best)], 2)[0]
    assert chosen['score'] == {**expected, 'mean_return': pytest.approx(expected['mean_return'])}
