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
                                  'episodes': 400}
