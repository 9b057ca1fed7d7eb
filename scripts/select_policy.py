# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Choose a policy among a method's validated runs by the selection episodes alone.

    python scripts/select_policy.py                  # each method's choice, from the runs so far
    python scripts/select_policy.py --write          # results/selection.json (all runs needed)

The rule, fixed before any validated run finished: each candidate is a run's best.pt (itself kept
by validation, ua2mdc_ros.tools.validation; the Stable-Baselines3 peer's best.zip, kept by its
EvalCallback, scripts/sb3_peer.py), scored once on the selection set
(sim_bridge.episode_seeds.SELECTION_SEED: 200 variable-wind + 200 extreme-wind episodes that
neither training nor validation met; evaluation_selection.json). The chosen candidate has the
fewest crashes over both scenarios; ties go to more successes, then to the higher mean return (the
mean of the two scenarios' means), then to the lower seed. The shipped policy is UA2-MDC's choice;
TD3's and the Stable-Baselines3 peer's are chosen by the same rule, so the test episodes compare
like with like. No test episode (sim_bridge.episode_seeds.TEST_SEED) is read here.

One amendment, made after td3_val_seed3's selection evaluation and before any test episode was
flown: a candidate must land. That run never learned to; its best.pt hovers until the time
limit in 399 of the 400 selection episodes, so it never crashes, and the rule above would have
chosen it. A candidate now needs successes in at least half of each scenario's selection
episodes (LEAST_SUCCESS_RATE); the others are listed as not landing and never chosen. Among the
candidates that land, the ranking is the rule above, unchanged.
"""

import argparse
import json
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the plan whose runs it chooses among
from run_experiments import RUNS, SELECTION, VALIDATED_METHODS  # noqa: E402
# the rule, in one place: the candidates' order is their seed
from ua2mdc_ros.tools.choose_policy import LEAST_SUCCESS_RATE, rank, score  # noqa: E402


def candidates(method: str, runs: Path = RUNS):
    """Return (a method's scored candidates, best first, the seeds still without a score)."""
    validated = VALIDATED_METHODS[method]
    found, missing = [], []
    for seed in validated.seeds:
        path = runs / validated.run_name(seed) / 'evaluation_selection.json'
        if not path.exists():
            missing.append(seed)
            continue
        evaluation = json.loads(path.read_text())
        found.append({'seed': seed, 'order': seed, 'run': path.parent.name,
                      'checkpoint': f'{path.parent.name}/{validated.best}',
                      'score': score(evaluation)})
    ranked, not_landing = rank(found)
    return ranked + not_landing, missing


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--write', action='store_true',
                        help='write results/selection.json (refused until every run is scored)')
    args = parser.parse_args(argv)
    selection, incomplete = {}, []
    for method in VALIDATED_METHODS:
        scored, missing = candidates(method, RUNS)
        if missing:
            incomplete.append(f'{method} seeds {missing}')
        ranked, not_landing = rank(scored)
        for place, candidate in enumerate(ranked, 1):
            s = candidate['score']
            print(f"{method} {place}. seed {candidate['seed']}: {s['crashes']} crashes, "
                  f"{s['successes']} successes of {s['episodes']}, mean return "
                  f"{s['mean_return']:.1f}")
        for candidate in not_landing:
            print(f"{method} seed {candidate['seed']} not a candidate: it succeeds in only "
                  f"{candidate['score']['least_success_rate']:.1%} of a scenario's episodes "
                  f'(at least {LEAST_SUCCESS_RATE:.0%} needed)')
        selection[method] = {'chosen': ranked[0] if ranked else None, 'ranking': ranked,
                             'not_landing': not_landing, 'missing_seeds': missing}
    if args.write:
        if incomplete:
            print(f"select_policy: not written, still unscored: {'; '.join(incomplete)}",
                  file=sys.stderr)
            return 1
        SELECTION.write_text(json.dumps(selection, indent=1) + '\n')
        print(f'select_policy: wrote {SELECTION}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
