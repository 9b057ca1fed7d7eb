# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The shield's design study: which conservative decision rule lowers crashes, and at what cost.

    python scripts/shield_design.py                  # every rule on every finished run, resumably
    python scripts/shield_design.py --table          # results/shield_design/README.md only

Flies each finished UA2-MDC run of DESIGN_RUNS under each rule of RULES, through `evaluate`, on
development seeds of their own (DEVELOPMENT_SEED: variable wind, + 1 extreme wind), disjoint
from the training seeds (0-4), the evaluation seeds (5000-5002) and the shield's calibration
seed (6000): the shield is designed here and judged on the evaluation seeds, never tuned on
them. Every rule meets the very same episodes (evaluate seeds each episode on its own), so a
rule is compared with the deployment rule episode by episode: the crashes it avoids and the
crashes it adds, with an exact two-sided sign test on those discordant episodes.

Writes results/shield_design/<run>/<rule>.json (evaluate's output, every episode in it) and .log,
thresholds.json (the shield thresholds at each quantile of QUANTILES, from the run's calibration
flights, as `python -m ua2mdc_ros.tools.calibrate_shield` calibrates them), and README.md, the
table, regenerated from those files.
"""

import argparse
import json
from pathlib import Path
import subprocess
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the results' statistics and agents
from report.common import changes_cell, crash_changes, percent, UA2MDC_AGENTS  # noqa: E402
from report.safety import decisions_shielded  # noqa: E402
from report.stats import wilson_interval  # noqa: E402
from sim_bridge.episode_seeds import SHIELD_DESIGN_SEED  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / 'results' / 'shield_design'
RUNS = ROOT / 'results' / 'runs'
DESIGN_RUNS = ('ua2mdc_seed0', 'ua2mdc_seed1', 'ua2mdc_risk_seed0', 'ua2mdc_risk_seed1')
DEVELOPMENT_SEED = SHIELD_DESIGN_SEED
EPISODES = 200                  # per scenario, variable and extreme
QUANTILES = (0.5, 0.8, 0.95)    # shield thresholds (0.95: the default calibration)
# (name, what it does, evaluate arguments); {q0.5} stands for the run's threshold at 0.5
RULES = (
    ('deployment', 'the deployment rule: highest mean CVaR (lambda 0), alpha 0.25', []),
    ('lambda-1', 'lambda -1 at every decision', ['--deploy-lambda', '-1']),
    ('alpha0.1', 'alpha 0.1 at every decision', ['--alpha', '0.1']),
    ('alpha0.1_lambda-1', 'alpha 0.1 and lambda -1 at every decision',
     ['--alpha', '0.1', '--deploy-lambda', '-1']),
    ('candidates20_lambda-1', '20 candidates and lambda -1 at every decision',
     ['--num-candidates', '20', '--deploy-lambda', '-1']),
    ('shield_q0.95', 'the shield (alpha 0.1, lambda -1) above the 0.95 quantile (default)',
     ['--shield-threshold', '{q0.95}']),
    ('shield_q0.8', 'the shield above the 0.8 quantile', ['--shield-threshold', '{q0.8}']),
    ('shield_q0.5', 'the shield above the 0.5 quantile', ['--shield-threshold', '{q0.5}']),
)
SCENARIOS = ('variable', 'extreme')


def thresholds(run: str) -> dict:
    """{'q0.5': spread, ...}: the run's calibration flights' spreads at each of QUANTILES."""
    path = OUTPUT / run / 'thresholds.json'
    if path.exists():
        return json.loads(path.read_text())
    import numpy as np
    from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint
    from policies.cpu import configure_cpu
    from ua2mdc_ros.tools.calibrate_shield import (CALIBRATION_SEED, calibration_spreads,
                                                   DEFAULT_EPISODES)
    configure_cpu(1)
    agent = agent_from_checkpoint(read_checkpoint(RUNS / run / 'final.pt'),
                                  seed=CALIBRATION_SEED, buffer_size=1)
    spreads = calibration_spreads(agent, DEFAULT_EPISODES)
    found = {f'q{q:g}': float(np.quantile(spreads, q)) for q in QUANTILES}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(found, indent=1) + '\n')
    return found


def resolved(run: str, arguments: list) -> list:
    """Return a rule's evaluate arguments with each '{q0.8}' replaced by the run's threshold."""
    return [str(thresholds(run)[a[1:-1]]) if a.startswith('{') else a for a in arguments]


def evaluate(run: str, rule: str, arguments: list) -> None:
    """Fly one run under one rule (skipped when its JSON exists)."""
    output = OUTPUT / run / f'{rule}.json'
    if output.exists():
        return
    arguments = resolved(run, arguments)
    command = [sys.executable, '-m', 'ua2mdc_ros.tools.evaluate', str(RUNS / run / 'final.pt'),
               '--seed', str(DEVELOPMENT_SEED), '--episodes', str(EPISODES),
               '--extreme-episodes', str(EPISODES), '--torch-threads', '1', *arguments,
               '--output', str(output)]
    print(f'shield_design: {run} {rule}', flush=True)
    output.parent.mkdir(parents=True, exist_ok=True)
    with (OUTPUT / run / f'{rule}.log').open('w') as log:
        subprocess.run(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, check=True)


def load(run: str, rule: str):
    path = OUTPUT / run / f'{rule}.json'
    return json.loads(path.read_text()) if path.exists() else None


TABLE_HEADER = ['| agents | rule | seeds | scenario | crash rate | success rate | decisions '
                'shielded | crashes avoided / added (sign test p) |',
                '|---|---|---|---|---|---|---|---|']


def table(runs, per_seed: bool = False) -> list:
    """Markdown rows: each rule against the deployment rule, pooled over seeds or per seed."""
    lines = list(TABLE_HEADER)
    for agents, prefix in UA2MDC_AGENTS:
        members = [run for run in runs if run.startswith(f'{prefix}_seed')]
        groups = [[run] for run in members] if per_seed else [members]
        for group in groups:
            label = f"{agents}, seed {group[0].rsplit('seed', 1)[1]}" if per_seed else agents
            for rule, _, _ in RULES:
                lines += rule_rows(label, group, rule)
    return lines


def rule_rows(label: str, runs, rule: str) -> list:
    """Return a rule's row per scenario, pooled over the runs that have it and deployment's."""
    pairs = [(load(run, 'deployment'), load(run, rule)) for run in runs]
    pairs = [(base, found) for base, found in pairs if base and found]
    if not pairs:
        return []
    lines = []
    for scenario in SCENARIOS:
        base = [e for b, _ in pairs for e in b['episodes'][scenario]]
        this = [e for _, f in pairs for e in f['episodes'][scenario]]
        n = len(this)
        crashes = sum(e['outcome'] == 'crashed' for e in this)
        successes = sum(bool(e['success']) for e in this)
        paired = '-' if rule == 'deployment' else changes_cell(*crash_changes(base, this))
        lines.append(
            f'| {label} | {rule} | {len(pairs)} | {scenario} | '
            f'{percent(crashes / n, wilson_interval(crashes, n))} | '
            f'{percent(successes / n, wilson_interval(successes, n))} | '
            f'{decisions_shielded(this):.1%} | {paired} |')
    return lines


def write_table(runs) -> Path:
    rules = '\n'.join(f'- `{name}`: {what}' for name, what, _ in RULES)
    text = ["# The shield's design study (development seeds)", '',
            f'Generated by `python scripts/shield_design.py --table` from the files here. Each '
            f'finished UA2-MDC run of {", ".join(DESIGN_RUNS)} flies {EPISODES} variable-wind '
            f'(seed {DEVELOPMENT_SEED}) and {EPISODES} extreme-wind (seed '
            f'{DEVELOPMENT_SEED + 1}) episodes under each rule: development seeds, never the '
            'evaluation seeds the results are judged on. Rates pool the seeds (95 % Wilson '
            'interval). Crashes avoided / added: episodes that crashed under the deployment '
            'rule and not under this rule, and the reverse (the same seeded episodes), with an '
            'exact two-sided sign test. Decisions shielded: the fraction of decisions the '
            'shield made.', '', 'Rules:', rules, '', *table(runs), '', '## Per seed', '',
            *table(runs, per_seed=True), '']
    path = OUTPUT / 'README.md'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(text))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--table', action='store_true', help='only write the table')
    args = parser.parse_args(argv)
    runs = [run for run in DESIGN_RUNS if (RUNS / run / 'final.pt').exists()]
    if not args.table:
        for run in runs:
            for rule, _, arguments in RULES:
                evaluate(run, rule, arguments)
    print(f'shield_design: wrote {write_table(runs)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
