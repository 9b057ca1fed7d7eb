# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The rule that chooses the shipped policy reads selection episodes only."""

import json

from conftest import load_script


def selection_file(folder, variable, extreme):
    """Write an evaluation_selection.json from (crashes, successes, mean return) per scenario."""
    folder.mkdir(parents=True)
    rows = {name: {'episodes': 200, 'crashes': c, 'successes': s, 'rewards': r}
            for name, (c, s, r) in (('variable', variable), ('extreme', extreme))}
    (folder / 'evaluation_selection.json').write_text(json.dumps(rows))


def test_fewest_crashes_then_successes_then_return_then_the_lower_seed(tmp_path, monkeypatch):
    select = load_script('select_policy')
    method = type(select.VALIDATED_METHODS['td3'])('M', 'm', tuple(range(5)), ())
    monkeypatch.setitem(select.VALIDATED_METHODS, 'm', method)
    selection_file(tmp_path / 'm_seed0', (3, 180, 250.0), (9, 170, 200.0))   # 12 crashes
    selection_file(tmp_path / 'm_seed1', (1, 190, 240.0), (4, 180, 210.0))   # 5, 370
    selection_file(tmp_path / 'm_seed2', (2, 195, 240.0), (3, 175, 220.0))   # 5, 370, 230
    selection_file(tmp_path / 'm_seed3', (0, 196, 230.0), (5, 174, 230.0))   # 5, 370, 230
    ranked, missing = select.candidates('m', tmp_path)
    assert [c['seed'] for c in ranked] == [2, 3, 1, 0] and missing == [4]
    assert ranked[0]['score'] == {'crashes': 5, 'successes': 370, 'mean_return': 230.0,
                                  'episodes': 400, 'least_success_rate': 175 / 200}


def test_a_policy_that_does_not_land_is_never_chosen(tmp_path, monkeypatch, capsys):
    select = load_script('select_policy')
    runs = tmp_path / 'results' / 'runs'
    monkeypatch.setattr(select, 'SELECTION', tmp_path / 'results' / 'selection.json')
    for key, method in select.VALIDATED_METHODS.items():
        for seed in method.seeds:       # every seed lands: 10 crashes, 150 successes of 200
            selection_file(runs / method.run_name(seed), (5, 150, 100.0), (5, 150, 100.0))
    td3 = select.VALIDATED_METHODS['td3']
    hover = runs / td3.run_name(3) / 'evaluation_selection.json'   # never crashes, never lands
    hover.write_text(json.dumps({name: {'episodes': 200, 'crashes': 0, 'successes': 0,
                                        'rewards': -50.0} for name in ('variable', 'extreme')}))
    half = runs / td3.run_name(4) / 'evaluation_selection.json'    # lands in half: a candidate
    half.write_text(json.dumps({'variable': {'episodes': 200, 'crashes': 1, 'successes': 190,
                                             'rewards': 200.0},
                                'extreme': {'episodes': 200, 'crashes': 1, 'successes': 100,
                                            'rewards': 100.0}}))
    monkeypatch.setattr(select, 'RUNS', runs)
    assert select.main(['--write']) == 0
    chosen = json.loads(select.SELECTION.read_text())['td3']
    assert chosen['chosen']['seed'] == 4
    assert [c['seed'] for c in chosen['not_landing']] == [3]
    assert 3 not in [c['seed'] for c in chosen['ranking']]
    assert 'td3 seed 3 not a candidate: it succeeds in only 0.0%' in capsys.readouterr().out
