# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Choose among trained runs' checkpoints on fresh selection episodes, by the one selection rule.

    ros2 run ua2mdc_ros choose_policy runs/seed1/best.pt runs/seed2/best.pt runs/seed3/best.pt
    ros2 run ua2mdc_ros choose_policy ... --episodes 200 --output selection.json
    ros2 run ua2mdc_ros choose_policy ... --vehicle /cart      # your vehicle flies them

Each candidate (a run's best.pt, from `train --validate-every` or from a trainer_node that
validates, or a crowd) flies deployed on the selection episodes
(sim_bridge.episode_seeds.SELECTION_SEED: N episodes in normal conditions and N in the hardest,
that no training and no validation flies): in this process on the windy lander (variable and
extreme wind), or with --vehicle through ROS on the vehicle of that namespace, each candidate
in turn its policy (ua2mdc_ros.nodes.selection_flights; the vehicle flies them as it flies a
trainer's validation). The rule: a candidate must land, with successes in at least
half of each scenario's episodes (a policy that hovers until the time limit never crashes
either); among those, the fewest crashes over both scenarios, then the most successes, then the
higher mean return (the mean of the two scenarios' means), then the earlier candidate. The study's
own choice (scripts/select_policy.py) applies this rule to its runs, the earlier seed first.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import List, Tuple

from policies.cpu import configure_cpu
from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint
from sim_bridge.episode_seeds import SELECTION_EPISODES, SELECTION_SEED
from ua2mdc_ros.tools.cli import one_line_errors
from ua2mdc_ros.tools.evaluate import evaluate_agent

# a candidate must land: a policy that hovers until the time limit never crashes either
LEAST_SUCCESS_RATE = 0.5   # successes, of each scenario's selection episodes


def score(evaluation: dict) -> dict:
    """Return a selection evaluation's crashes, successes and mean return over both scenarios."""
    scenarios = (evaluation['variable'], evaluation['extreme'])
    return {'crashes': sum(s['crashes'] for s in scenarios),
            'successes': sum(s['successes'] for s in scenarios),
            'mean_return': sum(s['rewards'] for s in scenarios) / 2,
            'episodes': sum(s['episodes'] for s in scenarios),
            'least_success_rate': min(s['successes'] / s['episodes'] for s in scenarios)}


def lands(candidate: dict) -> bool:
    return candidate['score']['least_success_rate'] >= LEAST_SUCCESS_RATE


def ranking_key(candidate: dict) -> tuple:
    """Smaller is better: fewest crashes, most successes, highest mean return, earlier order."""
    s = candidate['score']
    return (s['crashes'], -s['successes'], -s['mean_return'], candidate['order'])


def rank(candidates: List[dict]) -> Tuple[List[dict], List[dict]]:
    """-> (the candidates that land, best first; those that do not land)."""
    ranked = sorted((c for c in candidates if lands(c)), key=ranking_key)
    return ranked, [c for c in candidates if not lands(c)]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='choose_policy', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoints', type=Path, nargs='+', metavar='CHECKPOINT',
                        help='the candidates (best.pt files, or crowds)')
    parser.add_argument('--episodes', type=int, default=SELECTION_EPISODES,
                        help='selection episodes per scenario (the lander: variable and extreme '
                        'wind; a vehicle: its normal and its hardest conditions)')
    parser.add_argument('--output', type=Path, default=Path('selection.json'),
                        help='the ranking, as JSON')
    parser.add_argument('--vehicle', metavar='NAMESPACE',
                        help="fly the candidates through ROS on this vehicle's selection "
                        'episodes (its namespace, e.g. /cart; no other policy may command it)')
    parser.add_argument('--weights-key-file', default='',
                        help="with --vehicle: the key that signs the requests, the vehicle's "
                        "weights_key_file ('': the nodes' default key)")
    parser.add_argument('--torch-threads', type=int, default=1)
    return parser


def in_process_scores(paths: List[Path], checkpoints: List[dict], episodes: int) -> List[dict]:
    """Fly each candidate on the lander's selection episodes here; -> their scores."""
    scores = []
    for path, checkpoint in zip(paths, checkpoints):
        agent = agent_from_checkpoint(checkpoint, seed=SELECTION_SEED, buffer_size=1)
        scores.append(score(evaluate_agent(
            agent, str(path), checkpoint['algorithm'], checkpoint.get('metadata', {}).get('seed'),
            episodes, episodes, SELECTION_SEED, {})))
    return scores


def vehicle_scores(paths: List[Path], vehicle: str, episodes: int, key_file: str) -> List[dict]:
    """Fly each candidate through ROS on the vehicle's selection episodes; -> their scores."""
    from ua2mdc_ros.nodes.selection_flights import fly_selection
    from ua2mdc_ros.wire.weights_auth import load_or_create_key
    if not vehicle.startswith('/'):
        raise ValueError(f'--vehicle must be an absolute namespace (/{vehicle}?)')
    key = load_or_create_key(key_file or None)[0]
    flights = fly_selection(vehicle, [str(p.resolve()) for p in paths], episodes, key, key_file)
    return [score({name: {'crashes': s.crashes, 'successes': s.successes,
                          'rewards': s.mean_return, 'episodes': flight.episodes_per_scenario}
                   for name, s in (('variable', flight.variable), ('extreme', flight.extreme))})
            for flight in flights]


@one_line_errors('choose_policy')
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 2:
        raise ValueError('--episodes must be >= 2: a candidate must land in half of them')
    configure_cpu(args.torch_threads)
    checkpoints = [read_checkpoint(path) for path in args.checkpoints]
    for path, checkpoint in zip(args.checkpoints, checkpoints):
        training_seed = checkpoint.get('metadata', {}).get('seed')
        if training_seed in (SELECTION_SEED, SELECTION_SEED + 1):
            raise ValueError(f'{path} was trained on seed {training_seed}, one of the '
                             "selection episodes' seeds")
    if args.vehicle:
        try:
            scores = vehicle_scores(args.checkpoints, args.vehicle, args.episodes,
                                    args.weights_key_file)
        except KeyboardInterrupt:
            print('choose_policy: stopped (Ctrl-C) before every candidate flew: none chosen',
                  file=sys.stderr)
            return 130
    else:
        scores = in_process_scores(args.checkpoints, checkpoints, args.episodes)
    candidates = [{'checkpoint': str(path), 'order': order, 'score': candidate_score}
                  for order, (path, candidate_score) in enumerate(zip(args.checkpoints, scores))]
    ranked, not_landing = rank(candidates)
    for place, candidate in enumerate(ranked, 1):
        s = candidate['score']
        print(f"{place}. {candidate['checkpoint']}: {s['crashes']} crashes, {s['successes']} "
              f"successes of {s['episodes']}, mean return {s['mean_return']:.1f}")
    for candidate in not_landing:
        print(f"not a candidate: {candidate['checkpoint']} succeeds in only "
              f"{candidate['score']['least_success_rate']:.1%} of a scenario's episodes (at "
              f'least {LEAST_SUCCESS_RATE:.0%} needed)')
    chosen = ranked[0] if ranked else None
    args.output.write_text(json.dumps({
        'chosen': chosen, 'ranking': ranked, 'not_landing': not_landing,
        'episodes_per_scenario': args.episodes, 'seed': SELECTION_SEED,
        'vehicle': args.vehicle or 'the windy lander, in-process'}, indent=1) + '\n')
    if chosen is None:
        print("choose_policy: no candidate lands in half of each scenario's episodes: none "
              f'chosen ({args.output})', file=sys.stderr)
        return 1
    print(f"choose_policy: chose {chosen['checkpoint']} ({args.output})")
    return 0


if __name__ == '__main__':
    sys.exit(main())
