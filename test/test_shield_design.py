# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""scripts/shield_design.py: rules compared episode by episode with the deployment rule."""

import json

from conftest import load_script

shield_design = load_script('shield_design')


def write(folder, rule, outcomes, shielded=0.0):
    """One rule's evaluate output: per scenario, one episode of 10 steps per outcome."""
    episodes = [{'outcome': o, 'success': o == 'landed', 'steps': 10,
                 'shield_fraction': shielded} for o in outcomes]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f'{rule}.json').write_text(json.dumps(
        {'episodes': {scenario: episodes for scenario in shield_design.SCENARIOS}}))


def test_a_rule_counts_the_crashes_it_avoids_and_adds_on_the_same_episodes(
        tmp_path, monkeypatch):
    monkeypatch.setattr(shield_design, 'OUTPUT', tmp_path)
    base = ['crashed', 'crashed', 'crashed', 'landed', 'landed', 'timed_out']
    rule = ['landed', 'crashed', 'timed_out', 'crashed', 'landed', 'timed_out']
    for seed in (0, 1):
        write(tmp_path / f'ua2mdc_seed{seed}', 'deployment', base)
        write(tmp_path / f'ua2mdc_seed{seed}', 'lambda-1', rule, shielded=0.25)
    rows = shield_design.table(['ua2mdc_seed0', 'ua2mdc_seed1'])
    lambda_rows = [r for r in rows if '| lambda-1 |' in r]
    assert len(lambda_rows) == 2 and all('| 2 |' in r for r in lambda_rows)
    # per seed: episodes 1 and 3 avoid a crash, episode 4 adds one -> 4 / 2 over two seeds;
    # crashes 2 x 2 of 12 episodes, successes 2 x 2 of 12
    assert '| 4 / 2 (p = 0.69) |' in lambda_rows[0]
    assert '| 33.3 % [13.8, 60.9] | 33.3 % [13.8, 60.9] | 25.0% |' in lambda_rows[0]
    deployment = [r for r in rows if '| deployment |' in r][0]
    assert '| 50.0 % [25.4, 74.6] |' in deployment and deployment.endswith('| - |')
    # per seed: 2 / 1 each, crashes 2 of 6
    per_seed = [r for r in shield_design.table(['ua2mdc_seed0', 'ua2mdc_seed1'], per_seed=True)
                if '| lambda-1 |' in r]
    assert [r.split(' |')[0] for r in per_seed] == \
        ['| alpha 0.25, seed 0'] * 2 + ['| alpha 0.25, seed 1'] * 2
    assert all('| 1 |' in r and '| 2 / 1 (p = 1) |' in r and '| 33.3 % [9.7, 70.0] |' in r
               for r in per_seed)
    # a rule without its deployment run beside it is not tabulated
    write(tmp_path / 'ua2mdc_seed2', 'alpha0.1', rule)
    assert not any('| alpha0.1 |' in r for r in shield_design.table(['ua2mdc_seed2']))


def test_a_shield_rule_flies_at_the_runs_own_threshold(tmp_path, monkeypatch):
    monkeypatch.setattr(shield_design, 'OUTPUT', tmp_path)
    (tmp_path / 'ua2mdc_seed0').mkdir()
    (tmp_path / 'ua2mdc_seed0' / 'thresholds.json').write_text(
        json.dumps({'q0.5': 3.5, 'q0.8': 5.25, 'q0.95': 8.0}))
    rules = {name: arguments for name, _, arguments in shield_design.RULES}
    assert shield_design.resolved('ua2mdc_seed0', rules['shield_q0.95']) == \
        ['--shield-threshold', '8.0']
    assert shield_design.resolved('ua2mdc_seed0', rules['shield_q0.8']) == \
        ['--shield-threshold', '5.25']
    assert shield_design.resolved('ua2mdc_seed0', rules['alpha0.1']) == ['--alpha', '0.1']
