# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The crowd of validated members: its selection flights and test episodes."""

import json
from pathlib import Path
from typing import Optional

import numpy as np

from .common import (changes_cell, crash_changes, goal_cells, goal_verdict, outcome_cells,
                     percent, summary, TEST_COLUMNS)
from .stats import crash_auroc


CROWD_SCENARIOS = ('variable', 'extreme', 'heavy')
# issue 48's goal on the crowd's test episodes: (most crashes, least successes) per scenario
CROWD_GOAL = {'variable': (0.0, 0.98), 'extreme': (0.002, 0.97), 'heavy': (0.01, 0.90)}
# the test flights (results/crowd/test/<name>.json) and what each row is
CROWD_TEST_ROWS = (('chosen', 'the chosen crowd (shipped)'),
                   ('mean', "its members' mean"),
                   ('judged_cvar', 'its members judged by UA2-MDC critics (CVaR, eq. 9)'),
                   ('judged_min_q', 'its members judged by TD3 critics (min Q)'),
                   ('single', 'the single policy (`ua2mdc_lander`)'))


CROWD_CALIBRATION_EPISODES_TEXT = ("the members' spread over the crash-free flights of 100 + "
                                   '100 calibration episodes (6800 / 6801)')


def crowd_rule_label(job: dict, choice: dict) -> str:
    """Return what a flight's rule is; choice (choice.json) says which judges are of which kind."""
    rule = job['rule']
    if rule['name'] == 'mean':
        return "members' mean"
    judges = 'UA2-MDC judges (CVaR)' if job['judges'] == choice['judges']['cvar'] \
        else 'TD3 judges (min Q)'
    if rule['name'] == 'judged':
        return f'judged by {judges}'
    return f"gated at spread {rule['gate']:.3f}, margin {rule['margin']:g}, {judges}"


def crowd_selection(folder: Path) -> list:
    choice = json.loads((folder / 'choice.json').read_text())
    member_names = {name: ', '.join(Path(p).parent.name for p in paths)
                    for name, paths in choice['member_sets'].items()}
    lines = ['### Several validated policies flown as one: the crowd', '',
             "A crowd (`policies/safety/crowd.py`) flies the members' actions as one decision "
             'under a '
             'rule; `scripts/crowd_search.py` holds the rule that chose it, committed before '
             'its first flight, and the search log (`results/crowd/select.log`). Selection: '
             "the 200 + 200 selection episodes (8500 / 8501) of the single policies' choice; "
             f'the gate candidates come from {CROWD_CALIBRATION_EPISODES_TEXT}; no heavy '
             'episode and no test episode was flown before the choice.', '',
             '| candidate | members | rule | variable: crashes / successes / time-outs | '
             'extreme: crashes / successes / time-outs | chosen |', '|---|---|---|---|---|---|']
    kept = choice['kept_set']
    for path in sorted((folder / 'selection').glob('*.json')):
        if path.stem == 'calibration':
            continue
        evaluation = json.loads(path.read_text())
        job = evaluation['job']
        members = next((name for name, paths in choice['member_sets'].items()
                        if paths == job['members']), kept)
        mark = '**chosen**' if path.stem == choice['chosen'] else \
            ('kept (stage 1)' if path.stem == f'mean_{kept}' else '')
        lines.append(f'| {path.stem} | {members} | {crowd_rule_label(job, choice)} | '
                     f'{outcome_cells(evaluation)} | {mark} |')
    lines += ['', 'Member sets: ' + '; '.join(f'`{n}`: {m}' for n, m in member_names.items())
              + '.', '']
    return lines


def crowd_flight_auroc(evaluation: dict, key: str) -> Optional[float]:
    """
    Return the AUROC of a per-flight mean (key) telling heavy flights from extreme-wind ones.

    None where the flights lack it, or it never varies.
    """
    rows = evaluation['episodes']
    if not all(key in r for s in ('heavy', 'extreme') for r in rows[s]):
        return None
    values = np.array([r[key] for s in ('heavy', 'extreme') for r in rows[s]])
    if np.all(values == values[0]):   # a signal this decision does not have (no judges)
        return None
    heavy = np.array([s == 'heavy' for s in ('heavy', 'extreme') for _ in rows[s]])
    return crash_auroc(values, heavy)


def crowd_tests(folder: Path) -> list:
    tests = {name: json.loads((folder / 'test' / f'{name}.json').read_text())
             for name, _ in CROWD_TEST_ROWS if (folder / 'test' / f'{name}.json').exists()}
    labels = dict(CROWD_TEST_ROWS)
    if 'chosen' in tests:    # what it is; a peer that is the chosen crowd is flown once
        choice = json.loads((folder / 'choice.json').read_text())
        labels['chosen'] += ': ' + crowd_rule_label(tests['chosen']['job'], choice)
    if not tests:
        return ["The crowd's test flights are not yet committed.", '']
    goal = '; '.join(f'{s} crashes <= {100 * c:g} %, successes >= {100 * k:g} %'
                     for s, (c, k) in CROWD_GOAL.items())
    lines = ["On the crowd's test episodes (9200 / 9201 / 9202: variable, extreme and the "
             'heavy lander, gravity -11.5, which no training episode met; 500 each), flown '
             'once after the choice, with 95 % Wilson intervals. The goal: '
             f'{goal}.', '',
             '| decision | variable: crashes | successes | extreme: crashes | successes | '
             'heavy: crashes | successes | goal |', '|---|---|---|---|---|---|---|---|']
    for name, _ in CROWD_TEST_ROWS:
        if name not in tests:
            continue
        label = labels[name]
        cells, verdicts = [], []
        for scenario in CROWD_SCENARIOS:
            s = summary([(0, tests[name])], scenario)
            cells += [percent(s['crash_rate'], s['crash_interval']),
                      percent(s['success_rate'], s['success_interval'])]
            verdicts.append(f'{scenario} ' + goal_verdict(s['crash_rate'], s['success_rate'],
                                                          *CROWD_GOAL[scenario]))
        lines.append(f"| {label} | {' | '.join(cells)} | {'; '.join(verdicts)} |")
    lines.append('')
    if 'single' in tests:
        lines += ['Paired with the single policy on the same episodes: crashes single -> crowd, '
                  'the episodes only the single policy crashed / only the crowd crashed, and '
                  'the exact two-sided sign test on them (pooled: the three scenarios '
                  'together).', '',
                  '| decision | variable | extreme | heavy | pooled |', '|---|---|---|---|---|']
        for name, _ in CROWD_TEST_ROWS[:-1]:
            if name not in tests:
                continue
            label = labels[name]
            cells, pooled = [], [0, 0]
            for scenario in CROWD_SCENARIOS:
                before = tests['single']['episodes'][scenario]
                after = tests[name]['episodes'][scenario]
                avoided, added = crash_changes(before, after)
                pooled = [pooled[0] + avoided, pooled[1] + added]
                cells.append(f"{tests['single'][scenario]['crashes']} -> "
                             f"{tests[name][scenario]['crashes']}: "
                             f'{changes_cell(avoided, added)}')
            cells.append(changes_cell(*pooled))
            lines.append(f"| {label} | {' | '.join(cells)} |")
        lines.append('')
    rows = []
    for name, _ in CROWD_TEST_ROWS:
        if name not in tests or 'single' in tests[name]['job']:   # a single policy: no members
            continue
        label = labels[name]
        member = crowd_flight_auroc(tests[name], 'mean_member_spread')
        critic = crowd_flight_auroc(tests[name], 'mean_epistemic_std')
        judged = {s: np.mean([r['member_fraction'] for r in tests[name]['episodes'][s]])
                  for s in CROWD_SCENARIOS}
        rows.append(f'| {label} | ' + ' | '.join(
            '-' if v is None else f'{v:.2f}' for v in (member, critic)) + ' | ' +
            ' / '.join(f'{100 * judged[s]:.1f} %' for s in CROWD_SCENARIOS) + ' |')
    single = tests.get('single')
    critic = crowd_flight_auroc(single, 'mean_epistemic_std') if single else None
    if critic is not None:
        rows.append(f"| {dict(CROWD_TEST_ROWS)['single']} | - | {critic:.2f} | - |")
    lines += ['Does the crowd know an unfamiliar world? Per test flight, its mean member spread '
              "and its critics' mean epistemic spread: the AUROC of each telling heavy flights "
              'from extreme-wind ones (0.5: no better than chance; below 0.5: lower in heavy '
              'flights), and the share of decisions a member (not the mean) flew, per '
              'scenario.', '', '| decision | member spread AUROC | critic spread AUROC | '
              'decisions by a member: variable / extreme / heavy |', '|---|---|---|---|',
              *rows, '']
    continuity = [(n, json.loads(p.read_text())) for n, p in
                  ((n, folder / 'test' / f'continuity_{n}.json') for n in ('chosen', 'single'))
                  if p.exists()]
    if continuity:
        lines += ['The continuity row (test episodes 9000 / 9001, 500 each, which every '
                  'earlier test table reads):', '',
                  f'| decision | {TEST_COLUMNS[0]}', f'|---|{TEST_COLUMNS[1]}']
        lines += [f'| {labels[n]} | {goal_cells(e)} |' for n, e in continuity]
        lines.append('')
    return lines


def crowd_section(results: Path) -> list:
    folder = results / 'crowd'
    if not (folder / 'choice.json').exists():
        return []
    return crowd_selection(folder) + crowd_tests(folder)
