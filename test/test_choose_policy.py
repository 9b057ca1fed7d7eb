# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""choose_policy: candidates flown on the selection episodes and ranked by the selection rule."""

import json
from pathlib import Path

import pytest
from sim_bridge.episode_seeds import SELECTION_SEED
from ua2mdc_ros.tools import choose_policy

ROOT = Path(__file__).resolve().parents[1]
VALIDATED = ROOT / 'results' / 'runs' / 'ua2mdc_alpha0.1_val_seed3' / 'best.pt'


def candidate(order, variable, extreme):
    """Return a scored candidate from (crashes, successes, mean return) per scenario of 200."""
    rows = {name: {'episodes': 200, 'crashes': c, 'successes': s, 'rewards': r}
            for name, (c, s, r) in (('variable', variable), ('extreme', extreme))}
    return {'checkpoint': f'run{order}/best.pt', 'order': order,
            'score': choose_policy.score(rows)}


def test_the_rule_ranks_crashes_then_successes_then_return_then_order():
    candidates = [candidate(0, (3, 180, 250.0), (9, 170, 200.0)),     # 12 crashes
                  candidate(1, (1, 190, 240.0), (4, 180, 210.0)),     # 5, 370, 225
                  candidate(2, (2, 195, 240.0), (3, 175, 220.0)),     # 5, 370, 230
                  candidate(3, (0, 196, 230.0), (5, 174, 230.0)),     # 5, 370, 230: later
                  candidate(4, (0, 200, 260.0), (0, 99, 50.0)),       # never crashes: lands
                  candidate(5, (0, 0, -40.0), (0, 0, -60.0))]         # hovers: never lands
    ranked, not_landing = choose_policy.rank(candidates)
    assert [c['order'] for c in ranked] == [2, 3, 1, 0]
    assert [c['order'] for c in not_landing] == [4, 5]               # 99 of 200 is not half


def test_it_flies_each_candidate_on_the_selection_episodes_and_writes_the_ranking(
        tmp_path, capsys):
    if not VALIDATED.exists():
        pytest.skip('the validated run is not in this checkout')
    untrained = tmp_path / 'untrained.pt'
    from policies.files.checkpoint import make_agent, save_checkpoint
    agent = make_agent('td3', 8, [-1.0, -1.0], [1.0, 1.0], seed=0)
    save_checkpoint(untrained, agent)
    output = tmp_path / 'selection.json'
    code = choose_policy.main([str(untrained), str(VALIDATED), '--episodes', '2',
                               '--output', str(output)])
    selection = json.loads(output.read_text())
    out = capsys.readouterr().out
    # the untrained policy does not land; the validated one does (its flights are seeded)
    assert code == 0 and selection['chosen']['checkpoint'] == str(VALIDATED)
    assert [c['checkpoint'] for c in selection['not_landing']] == [str(untrained)]
    assert selection['seed'] == SELECTION_SEED and selection['episodes_per_scenario'] == 2
    assert selection['chosen']['score']['episodes'] == 4
    assert f'choose_policy: chose {VALIDATED}' in out


def test_a_mistake_is_one_line(tmp_path, capsys):
    assert choose_policy.main([str(tmp_path / 'missing.pt')]) == 2
    assert capsys.readouterr().err.count('\n') == 1
    assert choose_policy.main([str(tmp_path / 'missing.pt'), '--episodes', '1']) == 2
    assert '--episodes must be >= 2' in capsys.readouterr().err
