# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Short end-to-end training runs through the train and evaluate commands."""

import csv
import json

import pytest
from ua2mdc_ros.tools import evaluate, train

SMALL = ['--buffer-size', '5000', '--hidden-sizes', '32', '32', '--batch-size', '32',
         '--learning-starts', '64', '--validate-every', '0']
# validation on, after every episode, on 2 + 2 episodes (SMALL's --validate-every 0 comes first)
VALIDATED = ['--validate-every', '1', '--validation-episodes', '4']


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3', 'ddpg'])
def test_short_training_run_writes_log_checkpoint_and_evaluates(tmp_path, algorithm):
    out = tmp_path / algorithm
    assert train.main(['--algorithm', algorithm, '--episodes', '3', '--output-dir', str(out),
                       '--checkpoint-every', '2', *SMALL]) == 0
    rows = list(csv.DictReader((out / 'episodes.csv').open()))
    assert [int(r['episode']) for r in rows] == [1, 2, 3]
    assert all(r['outcome'] in ('crashed', 'landed', 'timed_out') for r in rows)
    assert int(rows[-1]['updates']) > 0        # gradient updates happened
    assert int(rows[-1]['total_steps']) == sum(int(r['steps']) for r in rows)
    assert (out / 'final.pt').exists() and (out / 'checkpoints' / 'episode_0002.pt').exists()
    result_file = tmp_path / 'eval.json'
    assert evaluate.main([str(out / 'final.pt'), '--episodes', '2', '--extreme-episodes', '1',
                          '--output', str(result_file)]) == 0
    result = json.loads(result_file.read_text())
    assert result['variable']['episodes'] == 2 and result['extreme']['episodes'] == 1
    assert result['variable']['crashes'] + result['variable']['landed'] + \
        result['variable']['timed_out'] == 2


def test_resumed_run_equals_uninterrupted_run(tmp_path):
    common = ['--algorithm', 'td3', '--checkpoint-every', '2', *SMALL]
    train.main([*common, '--episodes', '4', '--output-dir', str(tmp_path / 'whole')])
    train.main([*common, '--episodes', '2', '--output-dir', str(tmp_path / 'split')])
    train.main([*common, '--episodes', '4', '--output-dir', str(tmp_path / 'split'), '--resume'])

    def rows(name):
        return [(r['return'], r['steps'], r['critic_loss'])
                for r in csv.DictReader((tmp_path / name / 'episodes.csv').open())]
    assert rows('whole') == rows('split')


def test_evaluation_seed_must_differ_from_training_seed(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'ddpg', '--episodes', '1', '--seed',
                str(evaluate.DEFAULT_EVAL_SEED), '--output-dir', str(out), *SMALL])
    with pytest.raises(SystemExit):
        evaluate.main([str(out / 'final.pt'), '--episodes', '1', '--extreme-episodes', '1'])


def test_hyperparameter_of_another_algorithm_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        train.main(['--algorithm', 'td3', '--num-quantiles', '8', '--episodes', '1',
                    '--output-dir', str(tmp_path)])


def test_extreme_row_does_not_depend_on_how_many_variable_episodes_ran(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'ua2mdc', '--episodes', '1', '--output-dir', str(out), *SMALL])

    def extreme_episodes(variable_episodes, name):
        output = tmp_path / f'{name}.json'
        evaluate.main([str(out / 'final.pt'), '--episodes', str(variable_episodes),
                       '--extreme-episodes', '2', '--output', str(output)])
        return json.loads(output.read_text())['episodes']['extreme']
    assert extreme_episodes(1, 'one') == extreme_episodes(2, 'two')


def test_outcome_rows_keep_each_episode_s_outcome_and_nothing_else(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'td3', '--episodes', '1', '--output-dir', str(out), *SMALL])

    def flown(*rows):
        output = tmp_path / f'{len(rows)}.json'
        evaluate.main([str(out / 'final.pt'), '--episodes', '2', '--extreme-episodes', '1',
                       '--output', str(output), *rows])
        return json.loads(output.read_text())
    full, outcomes = flown(), flown('--episode-rows', 'outcomes')
    for scenario in ('variable', 'extreme'):
        assert outcomes[scenario] == full[scenario]          # the same episodes, summarised
        assert outcomes['episodes'][scenario] == [
            {'outcome': r['outcome'], 'success': r['success']} for r in full['episodes'][scenario]]


def test_evaluation_episodes_get_distinct_seeds():
    seeds = {evaluate.episode_seed(scenario, i)
             for scenario in (evaluate.DEFAULT_EVAL_SEED, evaluate.DEFAULT_EVAL_SEED + 1)
             for i in range(500)}
    assert len(seeds) == 1000 and not seeds & set(range(100))


def test_noise_free_actor_alone_is_one_candidate(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'ua2mdc', '--episodes', '1', '--output-dir', str(out), *SMALL])
    output = tmp_path / 'actor.json'
    evaluate.main([str(out / 'final.pt'), '--episodes', '1', '--extreme-episodes', '1',
                   '--num-candidates', '1', '--output', str(output)])
    result = json.loads(output.read_text())
    assert result['decision_overrides'] == {'num_candidates': 1}
    with pytest.raises(SystemExit):
        evaluate.main([str(out / 'final.pt'), '--episodes', '1', '--num-candidates', '0'])


def test_sigterm_stops_after_the_episode_and_saves_resume_state(tmp_path):
    import subprocess
    import sys
    out = tmp_path / 'run'
    process = subprocess.Popen(
        [sys.executable, '-m', 'ua2mdc_ros.tools.train', '--algorithm', 'td3', '--episodes', '500',
         '--output-dir', str(out), *SMALL], stderr=subprocess.PIPE, text=True)
    for line in process.stderr:  # the first progress line: an episode is done
        if line.startswith('episode '):
            break
    process.terminate()
    rest = process.stderr.read()
    assert process.wait(timeout=60) == 130, rest
    assert 'stopped after episode' in rest
    from policies.files.checkpoint import read_resume_state
    saved = read_resume_state(out / 'resume.pt')['run']['episodes']
    rows = list(csv.DictReader((out / 'episodes.csv').open()))
    assert 0 < saved == len(rows) < 500
    train.main(['--algorithm', 'td3', '--episodes', str(saved + 1), '--output-dir', str(out),
                '--resume', *SMALL])
    assert len(list(csv.DictReader((out / 'episodes.csv').open()))) == saved + 1


@pytest.mark.ros
def test_evaluation_recording_reads_back_as_the_evaluation(tmp_path):
    pytest.importorskip('rclpy')
    pytest.importorskip('mcap_ros2')
    from ua2mdc_ros.logs.recording import landing_lines, read_flight, segments_of
    out = tmp_path / 'run'
    train.main(['--algorithm', 'ua2mdc', '--episodes', '1', '--output-dir', str(out), *SMALL])
    output = tmp_path / 'evaluation.json'
    evaluate.main([str(out / 'final.pt'), '--episodes', '2', '--extreme-episodes', '1',
                   '--output', str(output), '--record', str(tmp_path / 'flights')])
    result = json.loads(output.read_text())
    for scenario in ('variable', 'extreme'):
        path = tmp_path / 'flights' / f'{scenario}.mcap'
        episodes = result['episodes'][scenario]
        records = list(read_flight(path))
        commands = [segments_of(r.message)['command'] for r in records
                    if r.topic == '/lander/command']
        transitions = [segments_of(r.message) for r in records
                       if r.topic == '/lander/transition']
        assert len(commands) == len(transitions) == sum(e['steps'] for e in episodes)
        assert commands == [t['action'] for t in transitions]
        returns = [sum(t['reward'][0] for t in transitions[:episodes[0]['steps']])]
        assert returns[0] == pytest.approx(episodes[0]['episode_return'], abs=1e-2)
        lines = landing_lines(path)
        assert len(lines) == len(episodes) + 1
        assert f"return {episodes[0]['episode_return']:.1f}" in lines[0]


def test_tensorboard_event_files_hold_the_csv_scalars(tmp_path):
    pytest.importorskip('tensorboard')
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from ua2mdc_ros.logs.training_log import SCALARS
    out = tmp_path / 'run'
    train.main(['--algorithm', 'ua2mdc', '--episodes', '3', '--output-dir', str(out),
                '--tensorboard', str(tmp_path / 'tb'), *SMALL])
    events = EventAccumulator(str(tmp_path / 'tb'))
    events.Reload()
    assert set(SCALARS) <= set(events.Tags()['scalars'])
    rows = list(csv.DictReader((out / 'episodes.csv').open()))
    for name in SCALARS:
        logged = events.Scalars(name)
        assert [e.step for e in logged] == [1, 2, 3]
        assert [e.value for e in logged] == pytest.approx([float(r[name]) for r in rows],
                                                          rel=1e-4, abs=1e-4)
    crashes = [r['outcome'] == 'crashed' for r in rows]
    assert events.Scalars('crash_rate_100')[-1].value == pytest.approx(sum(crashes) / 3, abs=0.01)


def test_a_fresh_run_never_overwrites_a_trained_one(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'td3', '--episodes', '1', '--output-dir', str(out), *SMALL])
    with pytest.raises(SystemExit, match='--resume'):
        train.main(['--algorithm', 'td3', '--episodes', '1', '--output-dir', str(out), *SMALL])
    train.main(['--algorithm', 'td3', '--episodes', '1', '--output-dir', str(out),
                '--overwrite', *SMALL])


def test_train_help_gives_every_hyperparameter_its_meaning_and_defaults():
    from ua2mdc_ros.tools.train import build_parser, hyperparameter_fields
    helps = {a.dest: a.help for a in build_parser()._actions}
    for name in hyperparameter_fields():
        text = helps[name]
        meaning = text.split(' (default: ')[0]
        assert meaning and meaning != name, name            # a comment in policies/config.py
        assert '(default: ' in text and ('ua2mdc' in text or 'td3' in text), name
    assert helps['cvar_alpha'].startswith('CVaR level alpha (default: ua2mdc 0.25)')
    assert 'td3 2, ddpg 1' in helps['num_critics']


def run_rows(folder):
    """episodes.csv without its timing columns: what a run computed, not how fast."""
    return [{k: v for k, v in row.items() if k not in ('wall_time_s', 'steps_per_s')}
            for row in csv.DictReader((folder / 'episodes.csv').open())]


def training_state(folder):
    """Return the resume state's weights digest, Adam moments, replay memory and generators."""
    from policies.files.checkpoint import read_resume_state
    state = read_resume_state(folder / 'resume.pt')
    moments = [tensor for optimizer in state['training']['optimizers'].values()
               for slot in optimizer['state'].values() for tensor in slot.values()]
    return (state['checkpoint']['digest'], [t.numpy().tobytes() for t in moments],
            state['training']['buffer']['obs'].numpy().tobytes(),
            state['training']['generators'], state['env_rng'], state['run']['episodes'],
            state['torch_rng'].numpy().tobytes())


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3'])
def test_a_seed_of_a_population_is_that_seed_trained_alone(tmp_path, algorithm):
    common = ['--algorithm', algorithm, '--episodes', '3', '--checkpoint-every', '2', *SMALL]
    assert train.main([*common, '--seeds', '5', '2', '--output-dir',
                       str(tmp_path / 'population_{seed}')]) == 0
    assert train.main([*common, '--seed', '2', '--output-dir', str(tmp_path / 'alone')]) == 0
    member, alone = tmp_path / 'population_2', tmp_path / 'alone'
    # the same episodes, updates, losses, weights, Adam moments and replay memory: each update
    # of the population's seed-2 agent saw the batches and noise the lone agent saw
    assert run_rows(member) == run_rows(alone) and int(run_rows(alone)[-1]['updates']) > 0
    assert training_state(member) == training_state(alone)
    assert json.loads((member / 'config.json').read_text()) == \
        json.loads((alone / 'config.json').read_text())
    # and the other seed is a different run, not a copy
    assert run_rows(tmp_path / 'population_5') != run_rows(alone)


@pytest.mark.slow
def test_a_population_resumes_and_its_seeds_resume_alone(tmp_path):
    common = ['--algorithm', 'ua2mdc', '--checkpoint-every', '2', *SMALL]
    whole, split = str(tmp_path / 'whole_{seed}'), str(tmp_path / 'split_{seed}')
    train.main([*common, '--episodes', '4', '--seeds', '0', '1', '--output-dir', whole])
    train.main([*common, '--episodes', '2', '--seeds', '0', '1', '--output-dir', split])
    train.main([*common, '--episodes', '4', '--seeds', '0', '1', '--output-dir', split,
                '--resume'])
    for seed in (0, 1):
        assert run_rows(tmp_path / f'whole_{seed}') == run_rows(tmp_path / f'split_{seed}')
    # a population's folder is a plain run's folder: one seed goes on alone from it
    alone = ['--algorithm', 'ua2mdc', '--checkpoint-every', '2', *SMALL, '--seed', '1']
    train.main([*common, '--episodes', '2', '--seeds', '0', '1', '--output-dir',
                str(tmp_path / 'then_{seed}')])
    train.main([*alone, '--episodes', '4', '--output-dir', str(tmp_path / 'then_1'),
                '--resume'])
    assert run_rows(tmp_path / 'then_1') == run_rows(tmp_path / 'whole_1')


def test_population_arguments_a_user_can_get_wrong(tmp_path, capsys):
    with pytest.raises(SystemExit, match=r'needs \{seed\}'):
        train.main(['--seeds', '0', '1', '--episodes', '1', '--output-dir', str(tmp_path)])
    with pytest.raises(SystemExit, match='repeats a seed'):
        train.main(['--seeds', '0', '0', '--episodes', '1'])
    # one seed's folder holds a run: refused before any other seed's folder is written
    (tmp_path / 'run_1').mkdir()
    (tmp_path / 'run_1' / 'final.pt').write_bytes(b'')
    with pytest.raises(SystemExit, match='holds a run'):
        train.main(['--seeds', '0', '1', '--episodes', '1', '--output-dir',
                    str(tmp_path / 'run_{seed}')])
    assert not (tmp_path / 'run_0').exists()


def test_sigterm_stops_a_population_with_every_seed_resumable(tmp_path):
    import subprocess
    import sys
    pattern = str(tmp_path / 'run_{seed}')
    process = subprocess.Popen(
        [sys.executable, '-m', 'ua2mdc_ros.tools.train', '--algorithm', 'td3', '--episodes', '500',
         '--seeds', '3', '4', '--output-dir', pattern, *SMALL], stderr=subprocess.PIPE,
        text=True)
    for line in process.stderr:  # a progress line: episodes are done
        if line.startswith('seed 3: episode '):
            break
    process.terminate()
    rest = process.stderr.read()
    assert process.wait(timeout=60) == 130, rest
    from policies.files.checkpoint import read_resume_state
    for seed in (3, 4):
        folder = tmp_path / f'run_{seed}'
        saved = read_resume_state(folder / 'resume.pt')['run']['episodes']
        assert 0 < saved == len(run_rows(folder)) < 500


def training_rows(out):
    """episodes.csv without its timing columns: what a run learned from, episode by episode."""
    return [{k: v for k, v in row.items() if k not in ('wall_time_s', 'steps_per_s')}
            for row in csv.DictReader((out / 'episodes.csv').open())]


def weights(path):
    from policies.files.checkpoint import read_checkpoint
    return read_checkpoint(path)['weights']


def assert_same_weights(a, b):
    import torch
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].keys() == b[name].keys()
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), f'{name}.{key}'


def test_validation_changes_nothing_of_what_training_learns(tmp_path):
    common = ['--algorithm', 'ua2mdc', '--episodes', '3', *SMALL]
    train.main([*common, '--output-dir', str(tmp_path / 'plain')])
    train.main([*common, *VALIDATED, '--output-dir', str(tmp_path / 'validated')])
    assert training_rows(tmp_path / 'plain') == training_rows(tmp_path / 'validated')
    assert_same_weights(weights(tmp_path / 'plain' / 'final.pt'),
                        weights(tmp_path / 'validated' / 'final.pt'))
    rows = list(csv.DictReader((tmp_path / 'validated' / 'validation.csv').open()))
    assert [int(r['episode']) for r in rows] == [1, 2, 3]
    assert not (tmp_path / 'plain' / 'best.pt').exists()


def test_best_pt_is_the_checkpoint_of_the_best_validation(tmp_path):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'td3', '--episodes', '3', '--checkpoint-every', '1', *SMALL,
                *VALIDATED, '--output-dir', str(out)])
    rows = list(csv.DictReader((out / 'validation.csv').open()))
    ranked = [(-(int(r['variable_crashes']) + int(r['extreme_crashes'])),
               int(r['variable_successes']) + int(r['extreme_successes']),
               (float(r['variable_return']) + float(r['extreme_return'])) / 2) for r in rows]
    best = max(range(len(rows)), key=lambda i: (ranked[i], -i))   # the first of equals
    assert [int(r['best']) for r in rows][best] == 1
    from policies.files.checkpoint import read_checkpoint
    best_pt = read_checkpoint(out / 'best.pt')
    assert best_pt['metadata']['episodes'] == best + 1
    assert best_pt['metadata']['validation']['episode'] == best + 1
    # the periodic checkpoint of that episode holds the same weights (best.pt: the policy's)
    periodic = weights(out / 'checkpoints' / f'episode_{best + 1:04d}.pt')
    assert set(best_pt['weights']) == {'actor', 'critic'}
    assert_same_weights(best_pt['weights'], {k: periodic[k] for k in ('actor', 'critic')})


def test_a_resumed_run_keeps_its_validation_state_exactly(tmp_path):
    common = ['--algorithm', 'td3', '--checkpoint-every', '2', *SMALL, *VALIDATED]
    train.main([*common, '--episodes', '4', '--output-dir', str(tmp_path / 'whole')])
    train.main([*common, '--episodes', '2', '--output-dir', str(tmp_path / 'split')])
    train.main([*common, '--episodes', '4', '--output-dir', str(tmp_path / 'split'), '--resume'])
    for name in ('episodes.csv', 'validation.csv'):
        whole = list(csv.DictReader((tmp_path / 'whole' / name).open()))
        split = list(csv.DictReader((tmp_path / 'split' / name).open()))
        drop = ('wall_time_s', 'steps_per_s')
        assert [{k: v for k, v in r.items() if k not in drop} for r in whole] == \
            [{k: v for k, v in r.items() if k not in drop} for r in split]
    assert_same_weights(weights(tmp_path / 'whole' / 'best.pt'),
                        weights(tmp_path / 'split' / 'best.pt'))


def safe_validation(agent, episode, episodes, seed=None):
    from ua2mdc_ros.runtime.validation_rule import ScenarioScore, Validation
    n = episodes // 2
    perfect = ScenarioScore(crashes=0, successes=n, mean_return=250.0)
    return Validation(episode, n, perfect, perfect)


def test_until_safe_stops_after_two_safe_validations_in_a_row(tmp_path, monkeypatch):
    monkeypatch.setattr(train, 'validate', safe_validation)
    out = tmp_path / 'run'
    assert train.main(['--algorithm', 'ddpg', '--episodes', '50', *SMALL, '--validate-every',
                       '2', '--until-safe', '--output-dir', str(out)]) == 0
    assert len(list(csv.DictReader((out / 'episodes.csv').open()))) == 4
    assert [int(r['safe']) for r in csv.DictReader((out / 'validation.csv').open())] == [1, 1]
    assert (out / 'final.pt').exists() and (out / 'best.pt').exists()


def test_validation_arguments_a_user_can_get_wrong(tmp_path):
    for wrong in (['--validation-episodes', '3'], ['--validate-every', '-1'],
                  ['--validate-every', '0', '--until-safe']):
        with pytest.raises(SystemExit):
            train.main(['--episodes', '1', '--output-dir', str(tmp_path), *wrong])


def test_evaluate_refuses_ua2mdc_flags_for_a_td3_checkpoint_and_prints_no_nan(
        tmp_path, capsys):
    out = tmp_path / 'run'
    train.main(['--algorithm', 'td3', '--episodes', '1', '--output-dir', str(out), *SMALL])
    for flags in (['--alpha', '0.1'], ['--shield'], ['--deploy-lambda', '-1']):
        with pytest.raises(SystemExit, match=r'risk-aware \(ua2mdc\) checkpoints only'):
            evaluate.main([str(out / 'final.pt'), '--episodes', '1', *flags])
    with pytest.raises(SystemExit, match='>= 0'):
        evaluate.main([str(out / 'final.pt'), '--episodes', '-1'])
    capsys.readouterr()
    assert evaluate.main([str(out / 'final.pt'), '--episodes', '1', '--extreme-episodes', '0',
                          '--output', str(tmp_path / 'e.json')]) == 0
    printed = capsys.readouterr().out
    assert 'nan' not in printed and 'no episodes flown' in printed
