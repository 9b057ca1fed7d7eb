# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Choose the shipped crowd (policies/safety/crowd.py) by a rule fixed before any of its flights.

    python scripts/crowd_search.py select --jobs 2   # the search on selection episodes
    python scripts/crowd_search.py test --jobs 2     # then the test episodes, flown once
    python scripts/make_results.py                   # the tables, from the committed flights

Every flight is an `evaluate_agent` flight, deployed, one JSON in results/crowd/ (each
episode's outcome, its members' mean spread, its critics' mean epistemic spread and the share
of decisions a member made);
a flight already written is never flown again, so both commands resume where they stopped.

**The rule** (committed before the first flight below):

1. The pool: every validated run's best.pt (UA2-MDC alpha 0.1, TD3: five seeds each) and the
   Stable-Baselines3 peer's best.zip (three seeds; its actor converts,
   ua2mdc_ros.tools.make_crowd), each already scored on the selection episodes
   (`evaluation_selection.json`, 200 variable + 200 extreme,
   sim_bridge.episode_seeds.SELECTION_SEED). Runs that do not land (choose_policy.lands) are
   left out; the rest are ranked by choose_policy.ranking_key (fewest crashes, then most successes,
   then mean return).
2. Member sets (by that ranking): `per_method` the best run of each method; `top3` and `top5`
   the best three and five; `ua2mdc2_td3` the best two UA2-MDC runs and the best TD3 run;
   `two_per_method` the best two of each method.
3. Stage 1: each member set flies the `mean` rule on the selection episodes. The set with the
   best score is kept (score: select_policy's, over the two scenarios: fewest crashes, then
   most successes, so a time-out counts against, then mean return; a set that does not land
   is never kept).
4. Calibration: the kept set, mean rule, flies 100 + 100 calibration episodes
   (CROWD_CALIBRATION_SEED, flown by nothing else); the gate candidates are the 75th, 90th
   and 97th percentiles of the members' spread over every decision of its crash-free flights.
5. Stage 2, on the kept set: `judged` by the UA2-MDC judges (the two best UA2-MDC runs' critics,
   CVaR at alpha 0.1, lambda 0), `judged` by the TD3 judges (the two best TD3 runs' twin
   critics, min Q), and `gated` by the UA2-MDC judges at each gate candidate with margin 0
   and 5. With stage 1's mean, the rule with the best score (as in 3) is chosen.
6. Heavy episodes are never flown before the choice; no test episode is read by `select`.

`test` then flies, on CROWD_TEST_SEED (9200 variable, 9201 extreme, 9202 heavy; 500 each): the
chosen crowd, its set's mean and UA2-MDC- and TD3-judged crowds (the peers: which part pays; a
peer that is the chosen crowd is flown once), and the single shipped policy
(models/ua2mdc_lander.pt); and the chosen crowd and the single policy on the continuity test
episodes (sim_bridge.episode_seeds.TEST_SEED, 9000 / 9001, 500 each).
"""

import argparse
from dataclasses import asdict
import json
from multiprocessing import get_context
import os
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'scripts'))
from run_experiments import RUNS, VALIDATED_METHODS  # noqa: E402
from ua2mdc_ros.tools.choose_policy import lands, ranking_key, score  # noqa: E402

OUT = ROOT / 'results' / 'crowd'
SELECTION_EPISODES = 200      # per scenario, as select_policy's
CALIBRATION_EPISODES = 100    # per scenario
TEST_EPISODES = 500           # per scenario, heavy included
GATE_PERCENTILES = (75, 90, 97)
MARGINS = (0.0, 5.0)
JUDGE_ALPHA = 0.1
SINGLE = ROOT / 'models' / 'ua2mdc_lander.pt'


def pool():
    """Return the validated best checkpoints that land, best first: [{name, method, ...}]."""
    found = []
    for method, validated in VALIDATED_METHODS.items():
        for seed in validated.seeds:
            run = RUNS / validated.run_name(seed)
            evaluation = json.loads((run / 'evaluation_selection.json').read_text())
            found.append({'name': run.name, 'method': method, 'seed': seed,
                          'path': str((run / validated.best).relative_to(ROOT)),
                          'score': score(evaluation)})
    landing = [c for c in found if lands(c)]
    return sorted(landing, key=lambda c: ranking_key({**c, 'order': c['name']}))


def member_sets(ranked):
    """Rule step 2: {set name: [checkpoint paths]}."""
    def best(method, count):
        return [c['path'] for c in ranked if c['method'] == method][:count]
    paths = [c['path'] for c in ranked]
    return {
        'per_method': [best(m, 1)[0] for m in VALIDATED_METHODS],
        'top3': paths[:3],
        'top5': paths[:5],
        'ua2mdc2_td3': best('ua2mdc', 2) + best('td3', 1),
        'two_per_method': [p for m in VALIDATED_METHODS for p in best(m, 2)],
    }


def judges(ranked):
    return {'cvar': [c['path'] for c in ranked if c['method'] == 'ua2mdc'][:2],
            'min_q': [c['path'] for c in ranked if c['method'] == 'td3'][:2]}


class SpreadObserver:
    """Per decision: the members' spread and who flew; per flight: its outcome (evaluate's)."""

    def __init__(self):
        self.flights = []   # (scenario, outcome, [spreads], member decisions)
        self.scenario = ''

    def start_scenario(self, scenario):
        self.scenario = scenario

    def on_reset(self, obs, info):
        self.spreads, self.epistemic, self.by_member = [], [], 0

    def on_step(self, obs, action, diagnostics, reward, next_obs, terminated, truncated, info):
        self.spreads.append(diagnostics.member_spread)
        self.epistemic.append(diagnostics.epistemic_std)
        self.by_member += int(diagnostics.member >= 0)
        if terminated or truncated:
            self.flights.append((self.scenario, str(info['outcome']), self.spreads,
                                 self.by_member, float(np.mean(self.epistemic))))


def fly(job):
    """One flight (a worker process): job -> its output file, written once."""
    from policies.files.checkpoint import load_agent
    from policies.cpu import configure_cpu
    from policies.safety.crowd import CrowdRule
    from ua2mdc_ros.tools.evaluate import evaluate_scenario, keep_episode_rows, summarise
    from ua2mdc_ros.tools.make_crowd import build_crowd
    configure_cpu(1)
    out = ROOT / job['output']
    if out.exists():
        return job['output']
    started = time.monotonic()
    if job.get('single'):
        agent = load_agent(ROOT / job['single'], buffer_size=1)
    else:
        agent = build_crowd([ROOT / p for p in job['members']],
                            [ROOT / p for p in job['judges']], CrowdRule(**job['rule']))
    observer = SpreadObserver()
    result = {'job': job, 'parameters': agent.parameter_count(), 'episodes': {}}
    offsets = {'variable': 0, 'extreme': 1, 'heavy': 2}
    for scenario, episodes in job['episodes'].items():
        records = evaluate_scenario(agent, scenario, episodes, job['seed'] + offsets[scenario],
                                    scenario, {}, quiet=True, flight_logger=observer)
        result[scenario] = summarise(records)
        result['episodes'][scenario] = [r._asdict() for r in records]
    keep_episode_rows(result, 'outcomes')
    for scenario in job['episodes']:
        mine = [f for f in observer.flights if f[0] == scenario]
        rows = result['episodes'][scenario]
        for row, (_, _, spreads, by_member, epistemic) in zip(rows, mine):
            row['mean_member_spread'] = float(np.mean(spreads))
            row['mean_epistemic_std'] = epistemic
            row['member_fraction'] = by_member / len(spreads)
    if job.get('calibration'):
        spreads = np.concatenate([f[2] for f in observer.flights if f[1] != 'crashed'])
        result['gate_candidates'] = {str(q): float(np.percentile(spreads, q))
                                     for q in GATE_PERCENTILES}
        result['crash_free_flights'] = sum(f[1] != 'crashed' for f in observer.flights)
    result['wall_time_s'] = time.monotonic() - started
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix('.tmp')
    tmp.write_text(json.dumps(result, indent=1) + '\n')
    os.replace(tmp, out)
    return job['output']


def crowd_job(name, folder, members, judge_paths, rule, seed, episodes, **extra):
    output = (OUT / folder / f'{name}.json').relative_to(ROOT)
    return {'name': name, 'output': str(output), 'members': members,
            'judges': judge_paths, 'rule': rule, 'seed': seed, 'episodes': episodes, **extra}


def flight_score(path) -> dict:
    """select_policy's score of a flight over its variable and extreme episodes."""
    return score(json.loads((ROOT / path).read_text()))


def best_of(outputs):
    """Return the name of the best scoring flight that lands (rule step 3), and the scores."""
    scored = [{'seed': name, 'order': name, 'score': flight_score(path)}
              for name, path in outputs.items()]
    landing = [c for c in scored if lands(c)]
    return min(landing, key=ranking_key)['seed'], scored


def run_jobs(jobs, workers: int, log):
    with get_context('spawn').Pool(workers, maxtasksperchild=1) as pool:
        for done in pool.imap_unordered(fly, jobs):
            log(f'flown: {done}')


def select(workers: int, log) -> dict:
    from sim_bridge.episode_seeds import CROWD_CALIBRATION_SEED, SELECTION_SEED
    ranked = pool()
    sets, judge_sets = member_sets(ranked), judges(ranked)
    selection = {'variable': SELECTION_EPISODES, 'extreme': SELECTION_EPISODES}
    mean = asdict_rule('mean')
    stage1 = [crowd_job(f'mean_{name}', 'selection', members, [], mean, SELECTION_SEED,
                        selection) for name, members in sets.items()]
    run_jobs(stage1, workers, log)
    kept, stage1_scores = best_of({j['name']: j['output'] for j in stage1})
    members = sets[kept[len('mean_'):]]
    log(f'stage 1 keeps {kept}')
    calibration = crowd_job('calibration', 'selection', members, [], mean,
                            CROWD_CALIBRATION_SEED,
                            {'variable': CALIBRATION_EPISODES, 'extreme': CALIBRATION_EPISODES},
                            calibration=True)
    run_jobs([calibration], 1, log)
    gates = json.loads((ROOT / calibration['output']).read_text())['gate_candidates']
    stage2 = [crowd_job('judged_cvar', 'selection', members, judge_sets['cvar'],
                        asdict_rule('judged'), SELECTION_SEED, selection),
              crowd_job('judged_min_q', 'selection', members, judge_sets['min_q'],
                        asdict_rule('judged'), SELECTION_SEED, selection)]
    for q, gate in gates.items():
        for margin in MARGINS:
            stage2.append(crowd_job(f'gated_p{q}_m{margin:g}', 'selection', members,
                                    judge_sets['cvar'],
                                    asdict_rule('gated', gate=gate, margin=margin),
                                    SELECTION_SEED, selection))
    run_jobs(stage2, workers, log)
    candidates = {kept: stage1[[j['name'] for j in stage1].index(kept)]}
    candidates.update({j['name']: j for j in stage2})
    chosen, stage2_scores = best_of({n: j['output'] for n, j in candidates.items()})
    choice = {'pool': ranked, 'member_sets': sets, 'judges': judge_sets,
              'stage1': stage1_scores, 'kept_set': kept[len('mean_'):],
              'gate_candidates': gates, 'stage2': stage2_scores, 'chosen': chosen,
              'chosen_job': candidates[chosen]}
    (OUT / 'choice.json').write_text(json.dumps(choice, indent=1) + '\n')
    log(f'chosen: {chosen}')
    return choice


def asdict_rule(name, **settings):
    from policies.safety.crowd import CrowdRule
    return asdict(CrowdRule(name, alpha=JUDGE_ALPHA, **settings))


def test(workers: int, log) -> None:
    from sim_bridge.episode_seeds import CROWD_TEST_SEED, TEST_SEED
    choice = json.loads((OUT / 'choice.json').read_text())
    members, judge_sets = choice['member_sets'][choice['kept_set']], choice['judges']
    episodes = {s: TEST_EPISODES for s in ('variable', 'extreme', 'heavy')}
    chosen = choice['chosen_job']
    continuity = {'variable': TEST_EPISODES, 'extreme': TEST_EPISODES}   # 9000 / 9001

    def single(name, seed, flown):
        return {'name': name, 'output': str((OUT / 'test' / f'{name}.json').relative_to(ROOT)),
                'single': str(SINGLE.relative_to(ROOT)), 'seed': seed, 'episodes': flown}
    peers = [crowd_job('mean', 'test', members, [], asdict_rule('mean'), CROWD_TEST_SEED,
                       episodes),
             crowd_job('judged_cvar', 'test', members, judge_sets['cvar'],
                       asdict_rule('judged'), CROWD_TEST_SEED, episodes),
             crowd_job('judged_min_q', 'test', members, judge_sets['min_q'],
                       asdict_rule('judged'), CROWD_TEST_SEED, episodes)]
    # a peer that is the chosen crowd itself is flown once, as `chosen`
    peers = [p for p in peers if (p['members'], p['judges'], p['rule']) !=
             (chosen['members'], chosen['judges'], chosen['rule'])]
    jobs = [crowd_job('chosen', 'test', chosen['members'], chosen['judges'], chosen['rule'],
                      CROWD_TEST_SEED, episodes),
            single('single', CROWD_TEST_SEED, episodes), *peers,
            crowd_job('continuity_chosen', 'test', chosen['members'], chosen['judges'],
                      chosen['rule'], TEST_SEED, continuity),
            single('continuity_single', TEST_SEED, continuity)]
    run_jobs(jobs, workers, log)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('command', choices=('select', 'test'))
    parser.add_argument('--jobs', type=int, default=2)
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    log_path = OUT / f'{args.command}.log'

    def log(line):
        line = f'{time.strftime("%Y-%m-%d %H:%M:%S")} {line}'
        print(line, flush=True)
        with log_path.open('a') as f:
            f.write(line + '\n')
    if args.command == 'select':
        select(args.jobs, log)
    else:
        test(args.jobs, log)
    return 0


if __name__ == '__main__':
    sys.exit(main())
