# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The validation recipe: best checkpoints, the selection and the test episodes."""

import csv
import json
from pathlib import Path
from typing import Optional

import numpy as np

from run_experiments import VALIDATED_METHODS
from select_policy import score as selection_score

from .common import (changes_cell, crash_changes, goal_cells, load_run, percent, save_figure,
                     summary, TEST_COLUMNS, TEST_GOAL)
from .stats import spearman, wilson_interval


TESTS = (('best', 'evaluation_test.json'), ('final', 'evaluation_test_final.json'))


def load_validated(folder: Path) -> Optional[dict]:
    """Return a validated run's logs (episodes, validations, evaluations), or None if unstarted."""
    run = load_run(folder)
    if run is None:
        return None
    path = folder / 'validation.csv'
    run['validations'] = list(csv.DictReader(path.open())) if path.exists() else []
    run['trained'] = (folder / 'final.pt').exists() or (folder / 'final.zip').exists()
    return run


def validated_status(label: str, seed: int, run: Optional[dict]) -> str:
    """Return a run's row: episodes trained, why it stopped, crashes, its best validation."""
    if run is None:
        return f'| {label} | {seed} | not started | | | | |'
    rows, validations = run['rows'], run['validations']
    last_two_safe = len(validations) >= 2 and all(v['safe'] == '1' for v in validations[-2:])
    stop = ('safe twice in a row' if last_two_safe else 'budget') if run['trained'] else \
        'training'
    best = [v for v in validations if v['best'] == '1']
    best_cell = '-'
    if best:
        b = best[-1]
        crashed = int(b['variable_crashes']) + int(b['extreme_crashes'])
        flown = 2 * int(b['episodes_per_scenario'])
        noun = 'crash' if crashed == 1 else 'crashes'
        best_cell = f"episode {b['episode']}: {crashed} {noun} of {flown}"
    crashes = sum(r['outcome'] == 'crashed' for r in rows)
    selection = run['evaluations'].get('evaluation_selection.json')
    selection_cell = '-' if selection is None else ' / '.join(
        f"{selection[s]['crashes']} crashes, {selection[s]['successes']} successes"
        for s in ('variable', 'extreme'))
    return (f'| {label} | {seed} | {len(rows)} | {stop} | {crashes} | {best_cell} | '
            f'{selection_cell} |')


def validated_tests(label: str, found: dict, kind: str) -> str:
    """Return a method's test row for best.pt or final.pt: pooled rates and the seed range."""
    evaluations = [(seed, found[seed]) for seed in sorted(found)]
    cells = []
    for scenario in ('variable', 'extreme'):
        pooled = summary(evaluations, scenario)
        for count, rate in (('crashes', 'crash'), ('successes', 'success')):
            rates = [e[scenario][count] / e[scenario]['episodes'] for _, e in evaluations]
            cells.append(f"{percent(pooled[f'{rate}_rate'], pooled[f'{rate}_interval'])} "
                         f'({100 * min(rates):.1f}-{100 * max(rates):.1f})')
    return f'| {label} | {kind} | {len(evaluations)} | ' + ' | '.join(cells) + ' |'


def plot_validations(validated: dict, path: Path) -> None:
    """Plot validation crashes (both scenarios) over training: a line per seed, a panel each."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    methods = list(VALIDATED_METHODS.values())
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.2), sharey=True,
                             squeeze=False)
    for ax, method in zip(axes[0], methods):
        for seed in method.seeds:
            run = validated.get(method.run_name(seed))
            if run and run['validations']:
                v = run['validations']
                ax.plot([int(r['episode']) for r in v],
                        [int(r['variable_crashes']) + int(r['extreme_crashes']) for r in v],
                        marker='.', label=f'seed {seed}')
        ax.set_title(method.label, fontsize=9)
        ax.set_xlabel('training episode')
        if ax.lines:
            ax.legend(fontsize=7)
    axes[0][0].set_ylabel('validation crashes (of 50)')
    save_figure(fig, path)


def load_all_validated(runs_dir: Path) -> dict:
    """Return {run name: its logs, or None if unstarted} for every validated run."""
    return {method.run_name(seed): load_validated(runs_dir / method.run_name(seed))
            for method in VALIDATED_METHODS.values() for seed in method.seeds}


def validated_section(runs_dir: Path, plot_path: Path) -> list:
    """Return the validated runs' section: each run, then best.pt and final.pt on the tests."""
    validated = load_all_validated(runs_dir)
    if not any(validated.values()):
        return []
    lines = ['### Validated runs, run by run', '',
             'Each run: `train --validate-every 50 --validation-episodes 50 --until-safe '
             "--episodes 1000` (the peer: SB3's EvalCallback on the same validation episodes). "
             'Crashes: training episodes that crashed, up to the stop. Best: the validation '
             'kept as best.pt (the peer: best.zip, by mean return). Selection: best.pt on '
             '200 + 200 selection episodes (variable / extreme).', '',
             '| method | seed | episodes | stopped | crashes | best validation | selection |',
             '|---|---|---|---|---|---|---|']
    for method in VALIDATED_METHODS.values():
        lines += [validated_status(method.label, seed, validated[method.run_name(seed)])
                  for seed in method.seeds]
    lines += ['']
    lines += validation_against_selection(validated)
    plot_validations(validated, plot_path)
    lines += [f'![validation crashes over training]({plot_path.name})', '']
    tested = []
    for method in VALIDATED_METHODS.values():
        for kind, file in TESTS:
            found = flown(validated, method, file)
            if found:
                tested.append(validated_tests(method.label, found, kind))
    selection_path = runs_dir.parent / 'selection.json'
    if tested:
        lines += ['On the test episodes (500 + 500, seeds 9000 / 9001), flown once after every '
                  'choice: pooled rates with 95 % Wilson intervals, (the range over seeds).', '',
                  '| method | checkpoint | seeds | variable: crashes | successes | extreme: '
                  'crashes | successes |', '|---|---|---|---|---|---|---|', *tested, '']
        lines += recipe_comparison(validated)
        lines += chosen_tests(validated, selection_path)
        lines += seed_tests(validated)
        lines += paired_tests(validated, selection_path)
    else:
        lines += ['No test episode has been flown yet (they are flown once every choice is '
                  'made).', '']
    return lines


def validation_crash_rate(row: dict) -> float:
    """Return one validation's crashes over both scenarios, as a share of its episodes."""
    crashes = int(row['variable_crashes']) + int(row['extreme_crashes'])
    return crashes / (2 * int(row['episodes_per_scenario']))


def validation_against_selection(validated: dict, last: int = 6) -> list:
    """Each scored run's best validation, last validations, selection and test scores."""
    def crashes(evaluation) -> tuple:   # both scenarios together, as the choice counts them
        both = selection_score(evaluation)
        return both['crashes'], both['episodes']

    rows, pairs = [], []   # pairs: (selection, test) crash rates of the runs flown on both
    for method in VALIDATED_METHODS.values():
        for seed in method.seeds:
            run = validated[method.run_name(seed)]
            selection = run and run['evaluations'].get('evaluation_selection.json')
            best = [v for v in run['validations'] if v['best'] == '1'] if selection else []
            if not best:
                continue
            recent = [validation_crash_rate(v) for v in run['validations'][-last:]]
            test = run['evaluations'].get('evaluation_test.json')
            counts = [None if e is None else crashes(e) for e in (selection, test)]
            cells = ['not flown' if c is None else percent(c[0] / c[1], wilson_interval(*c))
                     for c in counts]
            if test is not None:
                pairs.append([crashed / episodes for crashed, episodes in counts])
            rows.append(f"| {method.label} | {seed} | {best[-1]['episode']} | "
                        f'{100 * validation_crash_rate(best[-1]):.1f} % | '
                        f"{100 * float(np.mean(recent)):.1f} % | {' | '.join(cells)} |")
    if not rows:
        return []
    lines = ['How well a validation of 25 + 25 predicts the kept checkpoint: its crash rate at '
             f"the validation kept as best, the mean of the run's last {last} validations, and "
             'the best checkpoint on the 200 + 200 selection episodes and on the 500 + 500 test '
             'episodes (both scenarios together).', '',
             '| method | seed | best validation | its crashes | last validations, mean | '
             'selection crashes | test crashes |', '|---|---|---|---|---|---|---|', *rows, '']
    rho = spearman(*zip(*pairs)) if len(pairs) > 2 else None
    if rho is not None:
        lines += [f"Spearman's rank correlation of the selection and test crash rates over the "
                  f'{len(pairs)} runs flown on both: {rho:.2f}.', '']
    return lines


def flown(validated: dict, method, file: str) -> dict:
    """Return {seed: evaluation} of a method's runs that have the evaluation `file`."""
    return {seed: run['evaluations'][file] for seed in method.seeds
            if (run := validated[method.run_name(seed)]) and file in run['evaluations']}


def chosen_seeds(selection_path: Path) -> dict:
    """Return {method key: the seed select_policy chose}, for each method it chose for."""
    selection = json.loads(selection_path.read_text()) if selection_path.exists() else {}
    return {key: entry['chosen']['seed'] for key, entry in selection.items()
            if key in VALIDATED_METHODS and (entry or {}).get('chosen')}


def recipe_comparison(validated: dict) -> list:
    """Compare UA2-MDC's pooled best.pt extreme-wind test crashes with each peer's."""
    ours, *peers = VALIDATED_METHODS.values()
    found = flown(validated, ours, 'evaluation_test.json')
    if not found:
        return []
    mine = summary(list(found.items()), 'extreme')
    parts = []
    for peer in peers:
        theirs = flown(validated, peer, 'evaluation_test.json')
        if not theirs:
            continue
        other = summary(list(theirs.items()), 'extreme')
        if mine['crash_interval'][1] < other['crash_interval'][0]:
            verdict = 'below, intervals apart'
        elif mine['crash_interval'][0] > other['crash_interval'][1]:
            verdict = 'above, intervals apart'
        else:
            verdict = 'intervals overlap'
        parts.append(f"{peer.label} {percent(other['crash_rate'], other['crash_interval'])} "
                     f"over {other['seeds']} seeds ({verdict})")
    if not parts:
        return []
    return [f'Extreme-wind test crashes of best.pt, pooled: {ours.label} '
            f"{percent(mine['crash_rate'], mine['crash_interval'])} over {mine['seeds']} seeds; "
            + '; '.join(parts) + '.', '']


def chosen_tests(validated: dict, selection_path: Path) -> list:
    """Each method's chosen policy (select_policy) on the test episodes, against the goal."""
    rows = []
    for key, seed in chosen_seeds(selection_path).items():
        method = VALIDATED_METHODS[key]
        evaluation = flown(validated, method, 'evaluation_test.json').get(seed)
        if evaluation:
            rows.append(f'| {method.label} | seed {seed} | {goal_cells(evaluation)} |')
    if not rows:
        return []
    goal = '; '.join(f'{scenario} crashes <= {100 * c:g} %, successes >= {100 * s:g} %'
                     for scenario, (c, s) in TEST_GOAL.items())
    return ["Each method's chosen policy (`scripts/select_policy.py`: of its seeds that land, "
            'the one with the fewest crashes on the selection episodes) on the same test '
            f"episodes; UA2-MDC's is the shipped one. The goal: {goal}.", '',
            f'| method | chosen | {TEST_COLUMNS[0]}', f'|---|---|{TEST_COLUMNS[1]}', *rows, '']


def seed_tests(validated: dict) -> list:
    """Every run's best.pt and final.pt on the test episodes, seed by seed, against the goal."""
    rows = []
    for method in VALIDATED_METHODS.values():
        tests = [(kind, flown(validated, method, file)) for kind, file in TESTS]
        rows += [f'| {method.label} | {seed} | {kind} | {goal_cells(found[seed])} |'
                 for seed in method.seeds for kind, found in tests if seed in found]
    if not rows:
        return []
    return ['Seed by seed, best.pt against final.pt on the test episodes (95 % Wilson '
            'intervals of 500 episodes each) and the goal above:', '',
            f'| method | seed | checkpoint | {TEST_COLUMNS[0]}', f'|---|---|---|{TEST_COLUMNS[1]}',
            *rows, '']


def paired_cells(pairs: list) -> str:
    """Cells for [(before, after) evaluations] flown on the same test episodes, per scenario."""
    cells = []
    for scenario in ('variable', 'extreme'):
        before = sum(b[scenario]['crashes'] for b, _ in pairs)
        after = sum(a[scenario]['crashes'] for _, a in pairs)
        changes = [crash_changes(b['episodes'][scenario], a['episodes'][scenario])
                   for b, a in pairs]
        avoided, added = sum(c[0] for c in changes), sum(c[1] for c in changes)
        cells += [f'{before} -> {after}', changes_cell(avoided, added)]
    return ' | '.join(cells)


def paired_tests(validated: dict, selection_path: Path) -> list:
    """Pair best.pt with final.pt, and UA2-MDC's choice with each peer's, episode by episode."""
    def with_rows(method, file) -> dict:   # only evaluations that kept their episodes pair
        return {seed: e for seed, e in flown(validated, method, file).items() if 'episodes' in e}
    rows = []
    for method in VALIDATED_METHODS.values():
        finals = with_rows(method, 'evaluation_test_final.json')
        bests = with_rows(method, 'evaluation_test.json')
        pairs = [(finals[seed], bests[seed]) for seed in method.seeds
                 if seed in finals and seed in bests]
        if pairs:
            rows.append(f'| {method.label}: final.pt -> best.pt | {len(pairs)} | '
                        f'{paired_cells(pairs)} |')
    chosen = {key: with_rows(VALIDATED_METHODS[key], 'evaluation_test.json').get(seed)
              for key, seed in chosen_seeds(selection_path).items()}
    ours, *peers = VALIDATED_METHODS
    for peer in peers:
        if chosen.get(ours) and chosen.get(peer):
            rows.append(f'| chosen: {VALIDATED_METHODS[peer].label} -> '
                        f'{VALIDATED_METHODS[ours].label} | 1 | '
                        f'{paired_cells([(chosen[peer], chosen[ours])])} |')
    if not rows:
        return []
    return ['Paired on the same test episodes (each is seeded on its own, so episode i starts '
            'alike for every policy): crashes before -> after, and the episodes only the first '
            'crashed / only the second crashed, with the exact two-sided sign test on them.', '',
            '| comparison | seeds | variable: crashes | crashed by the first only / the second '
            'only | extreme: crashes | crashed by the first only / the second only |',
            '|---|---|---|---|---|---|', *rows, '']
