# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Scripts/sb3_peer.py: the public peer writes what our runs write, through evaluate's code."""

import csv
import json
from pathlib import Path

from conftest import load_script
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_peer_logs_and_evaluates_as_our_runs_do(tmp_path):
    pytest.importorskip('stable_baselines3')
    from ua2mdc_ros import evaluate
    from ua2mdc_ros.train import LOG_FIELDS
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
