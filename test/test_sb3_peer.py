# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Scripts/sb3_peer.py: the public peer writes what our runs write, through evaluate's code."""

import csv
import json
from pathlib import Path

from conftest import load_script
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_peer_logs_and_evaluates_as_our_runs_do(tmp_path):
    pytest.importorskip('stable_baselines3')
    from ua2mdc_ros.tools import evaluate
    from ua2mdc_ros.tools.train import LOG_FIELDS
    peer = load_script('sb3_peer')
    assert peer.main(['--seed', '3', '--episodes', '2', '--eval-episodes', '2',
                      '--output-dir', str(tmp_path)]) == 0
    rows = list(csv.DictReader((tmp_path / 'episodes.csv').open()))
    assert len(rows) == 2 and tuple(rows[0]) == LOG_FIELDS
    assert all(r['outcome'] in ('crashed', 'landed', 'timed_out') for r in rows)
    result = json.loads((tmp_path / 'evaluation.json').read_text())
    assert result['evaluation_seeds'] == {'variable': evaluate.DEFAULT_EVAL_SEED,
                                          'extreme': evaluate.DEFAULT_EVAL_SEED + 1}
    assert result['variable']['episodes'] == result['extreme']['episodes'] == 2
    # the same summary keys as evaluate's own output, and our TD3's parameter count (2 x 256)
    assert set(result['variable']) == set(evaluate.summarise([]))
    assert result['parameters'] == 206_340
    config = json.loads((tmp_path / 'config.json').read_text())
    assert config['config']['actor_lr'] == 5e-4 and config['config']['batch_size'] == 128


def test_a_stopped_or_killed_peer_resumes_as_if_it_had_not_stopped(tmp_path, monkeypatch):
    """
    Stopped after episode 2 (learning under way) and resumed: the run is the same run.

    The straight run saves its resume files after episode 2 as it goes on (--save-every 2); a
    copy of them, with the episodes.csv of the whole run (a run killed after episode 3), resumes
    to the same run as well.
    """
    pytest.importorskip('stable_baselines3')
    import shutil
    peer = load_script('sb3_peer')
    straight, stopped, killed = tmp_path / 'straight', tmp_path / 'stopped', tmp_path / 'killed'
    saved = []

    def save_and_keep_a_copy(out, *args):
        save_resume(out, *args)
        killed.mkdir()
        for name in ('resume.zip', 'resume.pt', 'config.json'):
            shutil.copy(out / name, killed / name)
        saved.append(len(rows(out)))
    save_resume = peer.save_resume
    monkeypatch.setattr(peer, 'save_resume', save_and_keep_a_copy)
    common = ['--seed', '3', '--episodes', '3', '--eval-episodes', '1']
    assert peer.main([*common, '--output-dir', str(straight), '--save-every', '2']) == 0
    assert saved == [2]     # after episode 2 only: never for the last episode
    monkeypatch.setattr(peer, 'save_resume', save_resume)
    shutil.copy(straight / 'episodes.csv', killed / 'episodes.csv')
    assert peer.main([*common, '--output-dir', str(stopped), '--stop-after', '2']) == 130
    assert (stopped / 'resume.pt').exists() and not (stopped / 'final.zip').exists()
    for resumed in (stopped, killed):
        assert peer.main([*common, '--output-dir', str(resumed), '--resume']) == 0
        assert not (resumed / 'resume.pt').exists()
        assert rows(resumed) == rows(straight) and len(rows(resumed)) == 3
        assert_same_model(straight / 'final.zip', resumed / 'final.zip')
    assert int(rows(stopped)[1]['updates']) > 0        # it stopped with learning under way


def rows(folder):
    return [{k: v for k, v in row.items() if k != 'wall_time_s'}
            for row in csv.DictReader((folder / 'episodes.csv').open())]


def assert_same_model(path_a, path_b):
    """Assert two SB3 TD3 files hold the same networks and optimiser states, to the bit."""
    import torch
    from stable_baselines3 import TD3
    a, b = TD3.load(path_a).get_parameters(), TD3.load(path_b).get_parameters()
    for part in ('policy', 'actor.optimizer', 'critic.optimizer'):
        flat_a = torch.cat([t.flatten() for t in _tensors(a[part])])
        flat_b = torch.cat([t.flatten() for t in _tensors(b[part])])
        assert torch.equal(flat_a, flat_b), part


def _tensors(tree):
    """Return the tensors of a state dict (an optimiser's included), in a fixed order."""
    import torch
    if torch.is_tensor(tree):
        return [tree.float()]
    if isinstance(tree, dict):
        return [t for key in sorted(tree, key=str) for t in _tensors(tree[key])]
    if isinstance(tree, (list, tuple)):
        return [t for item in tree for t in _tensors(item)]
    return [torch.tensor([float(tree)])] if isinstance(tree, (int, float)) else []


def test_the_validation_env_flies_the_episodes_of_our_validation():
    """SB3's evaluate_policy on validation_episodes and our validate() give the same episodes."""
    pytest.importorskip('stable_baselines3')
    from stable_baselines3.common.evaluation import evaluate_policy
    from ua2mdc_ros.runtime.validation_rule import score
    from ua2mdc_ros.tools.validation import validate
    import gymnasium as gym
    import sim_bridge.windy_lander
    peer = load_script('sb3_peer')
    model = peer.make_model(gym.make(sim_bridge.windy_lander.ENV_ID), 5, peer.TD3Config())
    ours = validate(peer.SB3Policy(model), episode=0, episodes=6)
    env = peer.validation_episodes(3)
    for _ in range(2):   # twice: each restart flies the same episodes again
        env.restart()
        returns, _ = evaluate_policy(model, env, n_eval_episodes=6, deterministic=True,
                                     return_episode_rewards=True, warn=False)
        theirs = [score(env.records[:3]), score(env.records[3:6])]
        assert theirs == [ours.variable, ours.extreme]
        assert np.mean(returns[:3]) == pytest.approx(ours.variable.mean_return, rel=1e-5)


def test_a_validated_peer_trains_the_same_episodes_and_resumes_its_validation(tmp_path,
                                                                              monkeypatch):
    """
    Validation changes nothing the run trains on; stopped and resumed, it validates the same.

    Four episodes, validated after episodes 2 and 4: the episodes equal an unvalidated run's,
    best.zip is scored on the selection episodes, and a run stopped after episode 2 and
    resumed writes the same validation.csv. --test then flies best.zip and final.zip on the
    test episodes, and run again it flies only what is missing.
    """
    pytest.importorskip('stable_baselines3')
    from sim_bridge.episode_seeds import SELECTION_SEED
    peer = load_script('sb3_peer')
    plain, validated, resumed = tmp_path / 'plain', tmp_path / 'validated', tmp_path / 'resumed'
    common = ['--seed', '4', '--episodes', '4', '--eval-episodes', '1']
    checks = ['--validate-every', '2', '--validation-episodes', '2', '--selection-episodes', '1']
    assert peer.main([*common, '--output-dir', str(plain)]) == 0
    assert peer.main([*common, *checks, '--output-dir', str(validated)]) == 0
    assert rows(validated) == rows(plain)
    assert_same_model(plain / 'final.zip', validated / 'final.zip')
    table = list(csv.DictReader((validated / 'validation.csv').open()))
    assert [r['episode'] for r in table] == ['2', '4'] and table[0]['best'] == '1'
    assert all(r['episodes_per_scenario'] == '1' for r in table)
    result = json.loads((validated / 'evaluation_selection.json').read_text())
    assert result['checkpoint'].endswith('best.zip')
    assert result['evaluation_seeds']['variable'] == SELECTION_SEED
    assert not (validated / 'evaluation.json').exists()
    assert peer.main([*common, *checks, '--output-dir', str(resumed), '--stop-after', '2']) == 130
    assert peer.main([*common, *checks, '--output-dir', str(resumed), '--resume']) == 0
    assert (resumed / 'validation.csv').read_text() == (validated / 'validation.csv').read_text()
    assert_same_model(resumed / 'best.zip', validated / 'best.zip')
    monkeypatch.setattr(peer, 'TEST_EPISODES', 1)
    assert peer.main(['--test', '--output-dir', str(validated)]) == 0
    for output, checkpoint in (('evaluation_test.json', 'best.zip'),
                               ('evaluation_test_final.json', 'final.zip')):
        result = json.loads((validated / output).read_text())
        assert result['checkpoint'].endswith(checkpoint) and result['training_seed'] == 4
        assert result['evaluation_seeds'] == {'variable': 9000, 'extreme': 9001}
        assert set(result['episodes']['variable'][0]) == {'outcome', 'success'}
    # Test episodes are flown once: a second --test flies only what is missing.
    (validated / 'evaluation_test.json').write_text('{"flown": "before"}\n')
    (validated / 'evaluation_test_final.json').unlink()
    assert peer.main(['--test', '--output-dir', str(validated)]) == 0
    assert (validated / 'evaluation_test.json').read_text() == '{"flown": "before"}\n'
    assert (validated / 'evaluation_test_final.json').exists()
