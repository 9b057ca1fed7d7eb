# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The risk dial (alpha), the shield and what the critics' spread foresees."""

from pathlib import Path
from typing import Optional

import numpy as np

from run_experiments import ALPHA_SEEDS, risk_evaluation, RISK_LEVELS, SEEDS

from .common import (ALPHA_RUNS, changes_cell, crash_changes, evaluated, goal_verdict, percent,
                     rate_cells, save_figure, SCENARIOS, SHIELD_GOAL, summary, training_crashes,
                     UA2MDC_AGENTS)
from .stats import crash_auroc


def alpha_sweep(runs: dict, path: Path) -> list:
    """Plot the paper's Fig. 2: crash rate per CVaR level, pooled over seeds 0-1."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    lines = [f"### CVaR level (the paper's Fig. 2), seeds {ALPHA_SEEDS[0]}-{ALPHA_SEEDS[-1]}",
             '', '| alpha | seeds | variable: crash rate | variable: success rate | '
             'extreme: crash rate | extreme: success rate |', '|---|---|---|---|---|---|']
    points = {'variable': [], 'extreme': []}
    seed_rows = ['', '| alpha | seed | evaluation crashes, variable / extreme (of 500 each) | '
                 'crashes in training |', '|---|---|---|---|']
    for alpha, prefix in ALPHA_RUNS:
        found = evaluated(runs, prefix, 'evaluation.json', ALPHA_SEEDS)
        if not found:
            lines.append(f'| {alpha} | 0 | - | - | - | - |')
            continue
        for scenario in ('variable', 'extreme'):
            s = summary(found, scenario)
            points[scenario].append((float(alpha), s['crash_rate'], *s['crash_interval']))
        lines.append(f'| {alpha} | {len(found)} | ' + ' | '.join(rate_cells(found)) + ' |')
        for seed, evaluation in found:
            crashes = ' / '.join(str(evaluation[scenario]['crashes']) for scenario, _ in SCENARIOS)
            seed_rows.append(f'| {alpha} | {seed} | {crashes} | '
                             f"{training_crashes(runs[f'{prefix}_seed{seed}'])} |")
    lines += seed_rows
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for scenario, marker in (('variable', 'o'), ('extreme', 's')):
        if points[scenario]:
            x, rate, low, high = map(np.array, zip(*points[scenario]))
            ax.errorbar(x, rate, yerr=[rate - low, high - rate], marker=marker, capsize=3,
                        label=scenario)
    ax.set_xlabel('CVaR alpha (training and decisions)')
    ax.set_ylabel('crash rate (95 % Wilson interval)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return lines + ['', f'![crash rate per alpha]({path.name})', '']


# the risk dial: (alpha, the risk-conditioned agent's evaluation there, fixed-alpha runs or None)
RISK_DIAL = tuple((alpha, risk_evaluation(alpha), dict(ALPHA_RUNS).get(alpha))
                  for alpha in sorted(('0.25', *RISK_LEVELS), key=float))


def dial_crashes(runs: dict, seeds) -> Optional[dict]:
    """{scenario: crashes at each alpha of RISK_DIAL, summed over seeds}; None if one is unrun."""
    found = [evaluated(runs, 'ua2mdc_risk', file, seeds) for _, file, _ in RISK_DIAL]
    if not all(len(f) == len(seeds) for f in found):
        return None
    return {scenario: [sum(e[scenario]['crashes'] for _, e in f) for f in found]
            for scenario in ('variable', 'extreme')}


def dial_rises(crashes: dict) -> list:
    """Return the dial's steps where the lower alpha crashes more: (scenario, alphas, crashes)."""
    alphas = [alpha for alpha, _, _ in RISK_DIAL]
    return [(scenario, f'{alphas[i + 1]} -> {alphas[i]}', f'{c[i + 1]} -> {c[i]}')
            for scenario, c in crashes.items() for i in range(len(c) - 1) if c[i] > c[i + 1]]


def dial_summary(runs: dict) -> str:
    """Whether lower alpha gives no more crashes, per seed and pooled over the seeds."""
    per_seed = {seed: dial_crashes(runs, (seed,)) for seed in SEEDS}
    seeds = tuple(seed for seed, crashes in per_seed.items() if crashes is not None)
    if not seeds:
        return 'No risk-conditioned seed is evaluated at every alpha yet.'
    rises = {seed: dial_rises(per_seed[seed]) for seed in seeds}
    text = ('Lower alpha, no more crashes (both scenarios, at every step of the dial): '
            f'{sum(not r for r in rises.values())} of {len(seeds)} evaluated seeds')
    where = [f'seed {seed}, {scenario}, alpha {step}: {counts} crashes'
             for seed, found in rises.items() for scenario, step, counts in found]
    text += f" (where not: {'; '.join(where)})." if where else '.'
    pooled = dial_rises(dial_crashes(runs, seeds))
    text += (f' Pooled over {len(seeds)} seeds: ' + (
        'no more crashes at every step in both scenarios.' if not pooled else
        'more crashes at ' + '; '.join(f'{scenario}, alpha {step} ({counts} crashes)'
                                       for scenario, step, counts in pooled) + '.'))
    return text


def decisions_shielded(episodes: list) -> float:
    """Return the fraction of the episodes' decisions that the shield made."""
    steps = sum(e['steps'] for e in episodes)
    shielded = sum(e.get('shield_fraction', 0.0) * e['steps'] for e in episodes)
    return shielded / steps if steps else 0.0


SHIELD_SCENARIOS = ('variable', 'extreme', 'heavy')


def unshielded_file(scenario: str) -> str:
    """Return the evaluation file with the shield off that holds `scenario`'s episodes."""
    return 'evaluation_heavy.json' if scenario == 'heavy' else 'evaluation.json'


def shield_pairs(runs: dict, prefix: str, scenario: str) -> list:
    """
    [(seed, off, on)]: a seed's episodes of `scenario` with the shield off and on.

    Only where both evaluations flew every episode of the same evaluation seed: evaluate seeds
    each episode on its own, so episode i off and episode i on start alike, and the shield's
    effect is read episode by episode.
    """
    shielded = dict(evaluated(runs, prefix, 'evaluation_shield.json'))
    pairs = []
    for seed, off in evaluated(runs, prefix, unshielded_file(scenario)):
        on = shielded.get(seed)
        evaluation_seed = off.get('evaluation_seeds', {}).get(scenario)
        if on is None or evaluation_seed is None or \
                evaluation_seed != on.get('evaluation_seeds', {}).get(scenario):
            continue
        off_episodes = off.get('episodes', {}).get(scenario) or []
        on_episodes = on.get('episodes', {}).get(scenario) or []
        if off_episodes and len(off_episodes) == len(on_episodes):
            pairs.append((seed, off_episodes, on_episodes))
    return pairs


def shield_row(scenario: str, agent: str, shield: str, found: list, pairs: list) -> str:
    """One row of the shield's table: rates over the seeds found, and the goal met or missed."""
    s = summary(found, scenario)
    episodes = [e.get('episodes', {}).get(scenario) for _, e in found]
    fraction = decisions_shielded([x for part in episodes for x in part]) if all(episodes) \
        else np.mean([e[scenario].get('shield_fraction', 0.0) for _, e in found])
    goal = SHIELD_GOAL.get(scenario)
    met = '-' if goal is None else goal_verdict(s['crash_rate'], s['success_rate'], *goal)
    changes = '-'
    if shield == 'on' and pairs:
        avoided, added = np.sum([crash_changes(off, on) for _, off, on in pairs], axis=0)
        changes = f'{changes_cell(int(avoided), int(added))}, {len(pairs)} seeds'
    return (f'| {scenario} | {agent} | {shield} | {len(found)} | '
            f"{percent(s['crash_rate'], s['crash_interval'])} | "
            f"{percent(s['success_rate'], s['success_interval'])} | {fraction:.1%} | "
            f'{changes} | {met} |')


def shield_per_seed(runs: dict) -> list:
    """Per seed and scenario: crashes and successes with the shield off -> on, paired."""
    lines = ['', 'Per seed, the same seeded episodes with the shield off and on (crashes '
             'avoided / added: crashed off and not on, and the reverse, with an exact '
             'two-sided sign test):', '',
             '| agent | seed | scenario | crashes, off -> on | successes, off -> on | '
             'decisions shielded | crashes avoided / added (sign test p) |',
             '|---|---|---|---|---|---|---|']
    for agent, prefix in UA2MDC_AGENTS:
        for scenario in SHIELD_SCENARIOS:
            for seed, off, on in shield_pairs(runs, prefix, scenario):
                crashes = [sum(e['outcome'] == 'crashed' for e in eps) for eps in (off, on)]
                successes = [sum(bool(e['success']) for e in eps) for eps in (off, on)]
                lines.append(f'| {agent} | {seed} | {scenario} | {crashes[0]} -> {crashes[1]} '
                             f'of {len(on)} | {successes[0]} -> {successes[1]} | '
                             f'{decisions_shielded(on):.1%} | '
                             f'{changes_cell(*crash_changes(off, on))} |')
    return lines


def safety_sections(runs: dict, path: Path) -> list:
    """Tabulate the risk dial and the uncertainty shield over seeds, and plot both."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    lines = ['### The risk dial: one risk-conditioned agent per seed, evaluated at each alpha', '',
             'Risk-conditioned UA2-MDC (`train --risk-conditioned`), seeds 0-4, against the '
             'fixed-alpha runs of the same alpha (seeds 0-1; 0.25: seeds 0-4).', '',
             '| alpha | agent | seeds | variable: crash rate | variable: success rate | '
             'extreme: crash rate | extreme: success rate |', '|---|---|---|---|---|---|---|']
    points = {'risk-conditioned': [], 'fixed alpha': []}
    for alpha, file, fixed in RISK_DIAL:
        for label, found in (('risk-conditioned', evaluated(runs, 'ua2mdc_risk', file)),
                             ('fixed alpha', evaluated(runs, fixed, 'evaluation.json')
                              if fixed else [])):
            if not found:
                continue
            points[label].append((float(alpha), summary(found, 'extreme')['crash_rate']))
            lines.append(f'| {alpha} | {label} | {len(found)} | ' + ' | '.join(rate_cells(found))
                         + ' |')
    lines += ['', dial_summary(runs), '']
    lines += ['### The uncertainty shield, off and on (UA2-MDC, seeds 0-4)', '',
              'The fixed-alpha agent (0.25) re-ranks its candidates when shielded; the '
              "risk-conditioned agent's actor also proposes them at the shield's alpha.", '',
              '| scenario | agent | shield | seeds | crash rate | success rate | '
              'decisions shielded | crashes avoided / added, paired (sign test p) | goal |',
              '|---|---|---|---|---|---|---|---|---|']
    bars = []
    for scenario in SHIELD_SCENARIOS:
        for agent, prefix in UA2MDC_AGENTS:
            pairs = shield_pairs(runs, prefix, scenario)
            for shield, file in (('off', unshielded_file(scenario)),
                                 ('on', 'evaluation_shield.json')):
                found = [(seed, e) for seed, e in evaluated(runs, prefix, file)
                         if scenario in e and e[scenario]['episodes']]
                if found:
                    lines.append(shield_row(scenario, agent, shield, found, pairs))
                    s = summary(found, scenario)
                    short = '' if prefix == 'ua2mdc' else ' (rc)'
                    bars.append((f'{scenario}{short}\n{shield}', s['crash_rate'],
                                 *s['crash_interval']))
    lines += shield_per_seed(runs)
    lines += spread_foresight(runs)
    fig, (dial, shield_axes) = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, marker in (('risk-conditioned', 'o'), ('fixed alpha', 's')):
        if points[label]:
            x, rate = map(np.array, zip(*points[label]))
            dial.plot(x, rate, marker=marker, label=label)
    dial.set_xlabel('CVaR alpha at decision time')
    dial.set_ylabel('extreme-wind crash rate')
    dial.set_xscale('log')
    dial.grid(alpha=0.3)
    dial.legend(fontsize=8)
    if bars:
        names, rate, low, high = zip(*bars)
        rate, low, high = map(np.array, (rate, low, high))
        shield_axes.bar(range(len(names)), rate, yerr=[rate - low, high - rate], capsize=3)
        shield_axes.set_xticks(range(len(names)), names, fontsize=8)
    shield_axes.set_ylabel('crash rate (95 % Wilson interval)')
    shield_axes.grid(alpha=0.3, axis='y')
    save_figure(fig, path)
    return lines + ['', f'![the risk dial and the shield]({path.name})', '']


def spread_foresight(runs: dict) -> list:
    """Tabulate how well an episode's mean epistemic spread singles out crashes (shield off)."""
    lines = ['', "Does the critics' disagreement single out the crashes? An episode's mean "
             'epistemic spread, crashed episodes against the others, shield off (AUROC: 0.5 '
             'is chance, 1 a perfect separation; mean over seeds, with the range):', '',
             '| scenario | seeds | AUROC | mean spread, crashed / other episodes |',
             '|---|---|---|---|']
    for scenario in SHIELD_SCENARIOS:
        aurocs, crashed_spread, other_spread = [], [], []
        for _, evaluation in evaluated(runs, 'ua2mdc', unshielded_file(scenario)):
            episodes = evaluation.get('episodes', {}).get(scenario) or []
            spread = np.array([e['mean_epistemic_std'] for e in episodes])
            crashed = np.array([e['outcome'] == 'crashed' for e in episodes], dtype=bool)
            auroc = crash_auroc(spread, crashed) if episodes else None
            if auroc is not None:
                aurocs.append(auroc)
                crashed_spread.append(spread[crashed].mean())
                other_spread.append(spread[~crashed].mean())
        if aurocs:
            lines.append(f'| {scenario} | {len(aurocs)} | {np.mean(aurocs):.2f} '
                         f'({min(aurocs):.2f}-{max(aurocs):.2f}) | '
                         f'{np.mean(crashed_spread):.2f} / {np.mean(other_spread):.2f} |')
    return lines
