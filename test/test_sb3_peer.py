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
