# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The shipped policy and its alarm: the lines the README and the guide quote."""

import json
from pathlib import Path

from run_experiments import VALIDATED_METHODS

from .common import crash_changes, evaluated, percent, pooled_rates, ROWS, scenario_rates, summary
from .crowd import CROWD_SCENARIOS
from .stats import sign_test
from .validated import flown, load_all_validated


def crowd_test_flights(results: Path) -> dict:
    """Return the crowd's test flights, {'chosen': ..., 'single': ...} of those committed."""
    paths = {n: results / 'crowd' / 'test' / f'{n}.json' for n in ('chosen', 'single')}
    return {n: json.loads(p.read_text()) for n, p in paths.items() if p.exists()}


def crowd_against_single(flown: dict) -> tuple:
    """Return ({name: crashes}, avoided, added): the crowd and the single policy, paired."""
    crashes = {n: sum(e[s]['crashes'] for s in CROWD_SCENARIOS) for n, e in flown.items()}
    changes = [crash_changes(flown['single']['episodes'][s], flown['chosen']['episodes'][s])
               for s in CROWD_SCENARIOS]
    return crashes, sum(c[0] for c in changes), sum(c[1] for c in changes)


def crowd_shipped_text(results: Path) -> list:
    """Return what the shipped crowd is and how it flies its test episodes (the README's)."""
    folder = results / 'crowd'
    if not (folder / 'choice.json').exists():
        return []
    job = json.loads((folder / 'choice.json').read_text())['chosen_job']
    members = ', '.join(Path(p).parent.name for p in job['members'])
    judges = ', '.join(Path(p).parent.name for p in job['judges'])
    rule = job['rule']
    how = {'mean': 'flying their mean action',
           'judged': 'flying the member its judges score highest',
           'gated': f"flying their mean until they disagree by more than {rule['gate']:.3f}"}
    text = [f"The shipped decision is a crowd (`models/ua2mdc_crowd.pt`) of {len(job['members'])} "
            f"validated policies ({members}), {how[rule['name']]}"
            + (f" (the critics of {judges}, CVaR at alpha {rule['alpha']:g})" if judges else '')
            + ', chosen on selection episodes alone (`scripts/crowd_search.py`).']
    flown = crowd_test_flights(results)
    if 'chosen' in flown:
        parts = []
        for scenario in CROWD_SCENARIOS:
            s = summary([(0, flown['chosen'])], scenario)
            parts.append(f"{scenario}: crashes {percent(s['crash_rate'], s['crash_interval'])}, "
                         f"successes {percent(s['success_rate'], s['success_interval'])}")
        text.append('On its test episodes (500 per scenario, flown once after every choice, '
                    '`results/crowd/test/chosen.json`; heavy: gravity -11.5, met by no '
                    f"training episode) it gives {'; '.join(parts)} (95 % Wilson intervals).")
        if 'single' in flown:
            crashes, avoided, added = crowd_against_single(flown)
            text.append(f"On the same episodes the single policy crashed {crashes['single']} "
                        f"times to the crowd's {crashes['chosen']}: {avoided} episodes crashed "
                        f'by the single policy alone, {added} by the crowd alone (sign test p '
                        f'= {sign_test(avoided, added):.2g}).')
    return text


def shipped_line(results: Path) -> str:
    """Return what the shipped decision is and how it flies, for the README beside the demo."""
    training = results / 'shipped_training'
    text = crowd_shipped_text(results)
    single = 'The single policy (`checkpoint:=ua2mdc_lander`)' if text else \
        'The shipped policy'
    source = training / 'source.json'
    if source.exists():
        run = json.loads(source.read_text())['run']
        text.append(f'{single} is `{run}` (best.pt), chosen among the validated '
                    'UA2-MDC seeds on selection episodes alone (`scripts/select_policy.py`).')
        test = training / 'evaluation_test.json'
        if test.exists():
            evaluation = json.loads(test.read_text())
            flown = f"{evaluation['variable']['episodes']} + {evaluation['extreme']['episodes']}"
            text.append(f'On test episodes that no choice had seen ({flown}, flown once after '
                        'every choice, `results/shipped_training/evaluation_test.json`) it '
                        f'gives {scenario_rates(evaluation)}.')
    path = training / 'evaluation.json'
    if not path.exists():
        text.append('Its evaluation on the fixed 500 + 500 episodes is not yet committed.')
    else:
        evaluation = json.loads(path.read_text())
        text.append(f"On the fixed evaluation episodes ({evaluation['variable']['episodes']} + "
                    f"{evaluation['extreme']['episodes']}, `results/shipped_training/"
                    f'evaluation.json`) it gives {scenario_rates(evaluation)} (95 % Wilson '
                    'intervals).')
    return ' '.join(text)


def alarm_reports(results: Path) -> list:
    """Return (policy folder name, report) of each fitted crash alarm (scripts/fit_alarm.py)."""
    return [(path.parent.name, json.loads(path.read_text()))
            for path in sorted((results / 'alarm').glob('*/report.json'))]


def alarm_row(report: dict, scenario: str, rate: str = '0.01') -> dict:
    return report['scenarios'][scenario]['alarm'][rate]


def alarm_section(results: Path) -> list:
    """Return the crash alarm's headline table, one row per policy and scenario, at 1 %."""
    reports = alarm_reports(results)
    if not reports:
        return []
    lines = ['### Crash alarm: warnings before a crash, on flights the fit never saw', '',
             "Each policy's alarm (`policies/safety/alarm.py`) was fitted by "
             '`scripts/fit_alarm.py` on '
             'its own calibration flights (seeds 6500 / 6501, and 6502 for the heavy lander '
             "where a policy's flights include it) and is reported on the evaluation flights "
             '(5000 / 5001 / 5002), at the threshold that puts 1 % of crash-free calibration '
             'flight time under alarm. Warned: crashes with an alarm before the crash; >= 1 s: '
             'the first alarm came at least 1 s before it (95 % Wilson interval); warning times '
             'count an unwarned crash as 0 s. The baselines are the raw epistemic spread and, '
             "for a crowd, its members' spread, each with its own threshold at the same "
             'false-alarm rate. Full reports, with 5 % and 10 % '
             'and the reliability diagrams: `alarm/<policy>/report.md`.', '',
             '| policy | scenario | crashes | alarm | warned | >= 1 s ahead | median warning '
             '(s) | non-crash time under alarm | Brier (constant) |',
             '|---|---|---|---|---|---|---|---|---|']
    for name, report in reports:
        for scenario, rows in report['scenarios'].items():
            pair = alarm_row(report, scenario)
            reliability = rows['reliability']
            for kind, label in (('model', 'fitted'), ('raw_spread', 'raw spread'),
                                ('raw_member_spread', 'raw member spread')):
                row = pair.get(kind)
                if not row or not row['crashes']:
                    continue
                low, high = row['recall_1s_interval']
                brier = (f"{reliability['brier']:.4f} ({reliability['brier_constant']:.4f})"
                         if kind == 'model' else '')
                lines.append(f"| {name} | {scenario} | {row['crashes']} | {label} | "
                             f"{row['recall']:.0%} | {row['recall_1s']:.0%} [{max(low, 0):.0%}, "
                             f"{high:.0%}] | {row['median_warning_s']:.2f} | "
                             f"{row['false_alarm_time']:.1%} | {brier} |")
    return lines + ['']


SHIPPED_ALARMS = ('ua2mdc_crowd', 'ua2mdc_lander')   # the shipped decision's first


def alarm_line(results: Path) -> str:
    """Return what the shipped decision's crash alarm does on unseen flights, for the guide."""
    reports = dict(alarm_reports(results))
    name = next((n for n in SHIPPED_ALARMS if n in reports), None)
    report = reports.get(name)
    if report is None or 'extreme' not in report['scenarios'] or not report['calibration']:
        return "The shipped decision's crash alarm is not yet fitted."
    model = alarm_row(report, 'extreme')['model']
    baseline = alarm_row(report, 'extreme')['raw_spread']
    members = alarm_row(report, 'extreme').get('raw_member_spread')
    wide = alarm_row(report, 'extreme', '0.1')['model']
    low, high = model['recall_1s_interval']
    return (f"Measured on {report['scenarios']['extreme']['flights']} extreme-wind flights that "
            f'the fit never saw (`results/alarm/{name}/report.md`), at 1 % false-alarm time '
            f"the shipped {'crowd' if 'crowd' in name else 'policy'}'s alarm came before "
            f"{model['recall']:.0%} of its "
            f"{model['crashes']} crashes, at least 1 s ahead for {model['recall_1s']:.0%} "
            f"[{low:.0%}, {high:.0%}] (median warning {model['median_warning_s']:.2f} s); the "
            f"raw epistemic spread with a threshold set the same way: {baseline['recall']:.0%} "
            f"and {baseline['recall_1s']:.0%} (median {baseline['median_warning_s']:.2f} s)"
            + (f"; its members' spread: {members['recall']:.0%} and {members['recall_1s']:.0%} "
               f"(median {members['median_warning_s']:.2f} s)" if members else '') + '. On '
            f"those flights {model['false_alarm_time']:.1%} of crash-free flight time was under "
            f"alarm; at 10 % false-alarm time, {wide['recall_1s']:.0%} of the crashes were "
            f"warned at least 1 s ahead (median {wide['median_warning_s']:.2f} s)."
            + (' At 1 % false-alarm time most of these crashes were warned less than 1 s ahead: '
               'treat the alarm as a last-moment warning, not a forecast.'
               if model['recall_1s'] < 0.5 else '')
            + (f" {model['crashes']} crashes are too few to say how early it warns in general."
               if model['crashes'] < 20 else ''))


def seeds_line(runs: dict, runs_dir: Path) -> str:
    """Return what the seeds say, for the README's results paragraph: the test rows first."""
    validated = load_all_validated(runs_dir)
    tested = [pooled_rates(method.label, found) for method in VALIDATED_METHODS.values()
              if (found := list(flown(validated, method, 'evaluation_test.json').items()))]
    first = [pooled_rates(label, found) for _, label, prefix, file in ROWS
             if (found := evaluated(runs, prefix, file))]
    lines = []
    if tested:
        lines.append('Validated while training, best checkpoint kept, on test episodes no choice '
                     'had seen (500 + 500 per seed, pooled, 95 % Wilson intervals): '
                     + '; '.join(tested) + '.')
    if first:
        lines.append('The first round (final checkpoint after 1000 episodes, evaluation episodes '
                     '5000 / 5001): ' + '; '.join(first)
                     + '. The paper: 0 crashes for UA2-MDC in both.')
    return '\n\n'.join(lines) or 'No run is evaluated yet.'


def crash_cells(evaluation: dict, scenarios) -> str:
    """Return an evaluation's crash rate per scenario, with its interval, as one clause."""
    return ', '.join(f"{percent(s['crash_rate'], s['crash_interval'])} {scenario}"
                     for scenario in scenarios
                     for s in [summary([(0, evaluation)], scenario)])


def summary_lines(runs_dir: Path, results: Path) -> str:
    """Return the README's five-line summary of the results, each line with its source."""
    lines = []
    flights = crowd_test_flights(results)
    if 'chosen' in flights:
        members = len(json.loads((results / 'crowd' / 'choice.json').read_text())
                      ['chosen_job']['members'])
        lines.append(f'- **What ships**: a crowd of {members} validated policies, chosen on '
                     'selection episodes alone; test crashes (500 episodes each; heavy: '
                     'gravity -11.5, never met in training) '
                     f"{crash_cells(flights['chosen'], CROWD_SCENARIOS)}.")
        if 'single' in flights:
            crashes, avoided, added = crowd_against_single(flights)
            lines.append(f"- **The crowd against the single policy**: {crashes['chosen']} "
                         f"crashes to {crashes['single']} on the same episodes (sign test p = "
                         f'{sign_test(avoided, added):.2g}).')
    single = results / 'shipped_training' / 'evaluation_test.json'
    if single.exists():
        evaluation = json.loads(single.read_text())
        lines.append('- **The single UA2-MDC policy** (`checkpoint:=ua2mdc_lander`): test '
                     f"crashes {crash_cells(evaluation, ('variable', 'extreme'))}.")
    validated = load_all_validated(runs_dir)
    methods = []
    for method in VALIDATED_METHODS.values():
        found = list(flown(validated, method, 'evaluation_test.json').items())
        if found:
            s = summary(found, 'extreme')
            methods.append(f"{method.label} {percent(s['crash_rate'], s['crash_interval'])} "
                           f'({len(found)} seeds)')
    if methods:
        lines.append('- **Over seeds** (validated, best checkpoint, extreme-wind test crashes): '
                     + '; '.join(methods) + '.')
    lines.append('- How each number was made, every table and plot, and the paper side by side: '
                 '[results/README.md](results/README.md); speed: '
                 '[bench/RESULTS.md](bench/RESULTS.md).')
    return '\n'.join(lines)
