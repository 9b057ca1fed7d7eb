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


def test_a_stopped_peer_resumes_as_if_it_had_not_stopped(tmp_path):
    """Stopped after episode 2 (learning under way) and resumed: the run is the same run."""
    pytest.importorskip('stable_baselines3')
    import torch
    from stable_baselines3 import TD3
    peer = load_script('sb3_peer')
    straight, stopped = tmp_path / 'straight', tmp_path / 'stopped'
    common = ['--seed', '3', '--episodes', '3', '--eval-episodes', '1']
    assert peer.main([*common, '--output-dir', str(straight)]) == 0
    assert peer.main([*common, '--output-dir', str(stopped), '--stop-after', '2']) == 130
    assert (stopped / 'resume.pt').exists() and not (stopped / 'final.zip').exists()
    assert peer.main([*common, '--output-dir', str(stopped), '--resume']) == 0
    assert not (stopped / 'resume.pt').exists()

    def rows(folder):
        return [{k: v for k, v in row.items() if k != 'wall_time_s'}
                for row in csv.DictReader((folder / 'episodes.csv').open())]
    assert rows(straight) == rows(stopped) and len(rows(stopped)) == 3
    assert int(rows(stopped)[1]['updates']) > 0        # it stopped with learning under way
    a = TD3.load(straight / 'final.zip').get_parameters()
    b = TD3.load(stopped / 'final.zip').get_parameters()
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
