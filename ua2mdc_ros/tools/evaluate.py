# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
`evaluate`: fly a checkpoint through variable and extreme wind; print a Table III/IV table.

    evaluate runs/ua2mdc_seed0/final.pt                  # 500 variable + 500 extreme episodes
    evaluate runs/ua2mdc_seed0/final.pt --num-candidates 1   # UA2-MDC's noise-free actor alone

The agent acts in deployment mode (UA2-MDC: the noise-free action among the candidates,
lambda = deploy_lambda; TD3/DDPG: the actor without noise) and does not learn.

Evaluation seeds are fixed (5000 for variable wind, 5001 for extreme wind; chosen before the
five-seed runs, disjoint from every training seed). Each episode i of a scenario gets its own
seed, derived from (scenario seed, i), for the env, the wind schedule and torch (the candidates'
parameter noise): episode i meets the same conditions and the same noise whatever ran before
it, so the extreme row does not depend on how many variable episodes ran first, and two
policies are compared on the very same episodes.
"""

import argparse
import json
from pathlib import Path
import sys
import time
from typing import Optional

import numpy as np
from policies.cpu import configure_cpu
from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint
from policies.registry import decision_settings_of, RISK_SETTINGS
from policies.safety.shield import Shield, ShieldedAgent, THRESHOLD_KEY
from sim_bridge.episode_seeds import episode_seed, EVALUATION_SEED
from sim_bridge.rollout import run_episode
from sim_bridge.windy_lander import WindyLunarLander
import torch
from ua2mdc_ros.logs.flight_log import FlightLogger, save_flight_log
from ua2mdc_ros.tools.cli import one_line_errors
from ua2mdc_ros.tools.progress import EpisodeProgress

DEFAULT_EVAL_SEED = EVALUATION_SEED   # variable wind; extreme wind uses DEFAULT_EVAL_SEED + 1
DEFAULT_EPISODES = 500


def summarise(records) -> dict:
    returns = [r.episode_return for r in records]
    return {
        'episodes': len(records),
        'rewards': float(np.mean(returns)) if records else float('nan'),
        'rewards_std': float(np.std(returns)) if records else float('nan'),
        'steps': float(np.mean([r.steps for r in records])) if records else float('nan'),
        'crashes': sum(r.outcome == 'crashed' for r in records),
        'successes': sum(r.success for r in records),
        'landed': sum(r.outcome == 'landed' for r in records),
        'timed_out': sum(r.outcome == 'timed_out' for r in records),
        'mean_epistemic_std': float(np.mean([r.mean_epistemic_std for r in records]))
        if records else float('nan'),
        'shield_fraction': float(np.mean([r.shield_fraction for r in records]))
        if records else float('nan'),
    }


class Observers:
    """Several run_episode observers as one."""

    def __init__(self, observers):
        self.observers = [o for o in observers if o is not None]

    def on_reset(self, *args) -> None:
        for observer in self.observers:
            observer.on_reset(*args)

    def on_step(self, *args) -> None:
        for observer in self.observers:
            observer.on_step(*args)


def evaluate_scenario(agent, scenario: str, episodes: int, seed: int, label: str,
                      decision_overrides: dict, record_dir: Optional[Path] = None,
                      quiet: bool = False, flight_logger: Optional[FlightLogger] = None,
                      env=None) -> list:
    """
    Fly `episodes` deployed episodes of a scenario seed; quiet: no progress lines.

    env: the vehicle's env (None: the windy lander in `scenario`); it is closed afterwards.
    """
    env = WindyLunarLander(scenario) if env is None else env
    progress = None if quiet else EpisodeProgress(episodes, every=25)
    recorder = None
    if record_dir is not None:  # ROS message types are needed only for recording
        from ua2mdc_ros.logs.recording import EpisodeRecorder, FlightWriter
        recorder = EpisodeRecorder(FlightWriter(record_dir / f'{label}.mcap'))
    if flight_logger is not None:
        flight_logger.start_scenario(label)
    observer = Observers([recorder, flight_logger])
    records = []
    for episode in range(episodes):
        this_seed = episode_seed(seed, episode)
        torch.manual_seed(this_seed)  # the candidates' noise of this episode, and only it
        record = run_episode(env, agent, explore=False, learn=False, seed=this_seed,
                             decision_overrides=decision_overrides, observer=observer)
        records.append(record)
        if progress is not None:
            progress.update(record)
    env.close()
    if recorder is not None:
        recorder.writer.close()
    if not quiet:
        print(f'evaluate: {label} done', file=sys.stderr)
    return records


def evaluate_agent(agent, checkpoint: str, algorithm: str, training_seed: Optional[int],
                   episodes: int, extreme_episodes: int, seed: int, overrides: dict,
                   record_dir: Optional[Path] = None, heavy_episodes: int = 0,
                   flight_logger: Optional[FlightLogger] = None) -> dict:
    """
    Both scenarios -> the contents of evaluation.json.

    `agent` needs act(obs, explore, **overrides) -> (action, DecisionDiagnostics) and
    parameter_count() (scripts/sb3_peer.py evaluates a Stable-Baselines3 model through this too).
    """
    started = time.monotonic()
    variable = evaluate_scenario(agent, 'variable', episodes, seed, 'variable', overrides,
                                 record_dir, flight_logger=flight_logger)
    extreme = evaluate_scenario(agent, 'extreme', extreme_episodes, seed + 1, 'extreme',
                                overrides, record_dir, flight_logger=flight_logger)
    # the harder condition no training episode met (windy_lander's 'heavy'), on request
    heavy = evaluate_scenario(agent, 'heavy', heavy_episodes, seed + 2, 'heavy', overrides,
                              record_dir, flight_logger=flight_logger) \
        if heavy_episodes else None
    result = {
        'checkpoint': checkpoint,
        'algorithm': algorithm,
        'parameters': agent.parameter_count(),
        'training_seed': training_seed,
        'evaluation_seeds': {'variable': seed, 'extreme': seed + 1},
        'decision_overrides': overrides,
        'variable': summarise(variable),
        'extreme': summarise(extreme),
        'episodes': {
            'variable': [r._asdict() for r in variable],
            'extreme': [r._asdict() for r in extreme],
        },
        'wall_time_s': time.monotonic() - started,
    }
    if heavy is not None:
        result['evaluation_seeds']['heavy'] = seed + 2
        result['heavy'] = summarise(heavy)
        result['episodes']['heavy'] = [r._asdict() for r in heavy]
    return result


# what each episode's row keeps: every field (the shield's and alarm's analyses read them), or
# the outcome only, enough to pair two policies episode by episode on the same seeded episodes
EPISODE_ROWS = ('full', 'outcomes')


def keep_episode_rows(result: dict, rows: str) -> dict:
    """Return the evaluation with its per-episode rows cut down to what `rows` keeps."""
    if rows == 'outcomes':
        result['episodes'] = {scenario: [{'outcome': r['outcome'], 'success': r['success']}
                                         for r in records]
                              for scenario, records in result['episodes'].items()}
    return result


def format_table(name: str, rows: dict, parameters: int) -> str:
    if not rows['episodes']:
        return f'{name}\n  (no episodes flown)'
    lines = [f'{name}', f"{'':<12}{'value':>10}"]
    for key, label in (('rewards', 'Rewards'), ('steps', 'Steps'), ('crashes', 'Crashes'),
                       ('successes', 'Success')):
        value = rows[key]
        text = f'{value:.0f}' if isinstance(value, float) else str(value)
        lines.append(f'{label:<12}{text:>10}')
    lines.append(f"{'Parameters':<12}{parameters:>10,}")
    return '\n'.join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='evaluate', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoint', type=Path)
    parser.add_argument('--episodes', type=int, default=DEFAULT_EPISODES,
                        help='variable-wind episodes')
    parser.add_argument('--extreme-episodes', type=int, default=DEFAULT_EPISODES,
                        help='extreme-wind episodes (wind 20, turbulence 2)')
    parser.add_argument('--heavy-episodes', type=int, default=0,
                        help="episodes of the harder 'heavy' scenario (extreme wind, gravity "
                             '-11.5), after the others; 0: none')
    parser.add_argument('--seed', type=int, default=DEFAULT_EVAL_SEED,
                        help='env seed of the variable scenario; the extreme one uses seed + 1, '
                             'the heavy one seed + 2')
    parser.add_argument('--alpha', type=float, default=None, help='CVaR level for decisions')
    parser.add_argument('--deploy-lambda', type=float, default=None,
                        help="lambda for decisions (UA2-MDC; default: the checkpoint's)")
    parser.add_argument('--num-candidates', type=int, default=None,
                        help='candidates per decision (UA2-MDC; 1: the noise-free actor alone)')
    parser.add_argument('--output', type=Path, default=None,
                        help='JSON file (default: evaluation.json beside the checkpoint)')
    parser.add_argument('--record', type=Path, default=None, metavar='DIR',
                        help='also write each scenario as a flight recording, DIR/<scenario>'
                             ".mcap (the nodes' topics, simulated time; needs rclpy, mcap)")
    parser.add_argument('--flight-log', type=Path, default=None, metavar='FILE',
                        help="also write every decision's uncertainty terms and each flight's "
                             'outcome to FILE (.npz; scripts/fit_alarm.py reads it)')
    parser.add_argument('--shield', action='store_true',
                        help='decide through the uncertainty shield, at the threshold the '
                             'checkpoint was calibrated with (calibrate_shield)')
    parser.add_argument('--shield-threshold', type=float, default=None,
                        help='the shield at this epistemic spread instead (implies --shield)')
    parser.add_argument('--shield-alpha', type=float, default=Shield.alpha,
                        help="the shield's CVaR level")
    parser.add_argument('--shield-lambda', type=float, default=Shield.ucb_lambda,
                        help="the shield's lambda")
    parser.add_argument('--episode-rows', choices=EPISODE_ROWS, default='full',
                        help='what the JSON keeps of each episode: every field, or its outcome '
                             'only (a smaller file that still pairs policies episode by episode)')
    parser.add_argument('--torch-threads', type=int, default=1)
    return parser


def shield_from(args, checkpoint: dict) -> Optional[Shield]:
    """Return the shield the flags ask for (None: no shield), or ValueError."""
    if not args.shield and args.shield_threshold is None:
        return None
    threshold = args.shield_threshold
    if threshold is None:
        threshold = checkpoint.get('metadata', {}).get(THRESHOLD_KEY)
        if threshold is None:
            raise ValueError(f'{args.checkpoint} has no calibrated shield threshold: run '
                             f'python -m ua2mdc_ros.tools.calibrate_shield {args.checkpoint}, '
                             'or give --shield-threshold')
    return Shield(threshold, args.shield_alpha, args.shield_lambda)


@one_line_errors('evaluate')
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    configure_cpu(args.torch_threads)
    checkpoint = read_checkpoint(args.checkpoint)
    training_seed = checkpoint.get('metadata', {}).get('seed')
    if training_seed is not None and training_seed in (args.seed, args.seed + 1, args.seed + 2):
        raise SystemExit(f'evaluate: evaluation seed {args.seed} (and +1, +2) must differ from '
                         f'the training seed {training_seed}')
    if min(args.episodes, args.extreme_episodes, args.heavy_episodes) < 0:
        raise SystemExit('evaluate: episode counts must be >= 0')
    agent = agent_from_checkpoint(checkpoint, seed=args.seed, buffer_size=1)  # never learns
    if not set(RISK_SETTINGS) <= set(decision_settings_of(agent)):
        given = [flag for flag, value in (
            ('--alpha', args.alpha), ('--deploy-lambda', args.deploy_lambda),
            ('--num-candidates', args.num_candidates),
            ('--shield', args.shield or args.shield_threshold is not None)) if value]
        if given:
            raise SystemExit(f"evaluate: {', '.join(given)} appl{'y' if len(given) > 1 else 'ies'}"
                             ' to risk-aware (ua2mdc) checkpoints only; this one is '
                             f"{checkpoint['algorithm']}"
                             + (' (its rule travels in its file: make_crowd)'
                                if checkpoint['algorithm'] == 'crowd' else ''))
    overrides = {}
    if args.alpha is not None:
        overrides['alpha'] = args.alpha
    if args.deploy_lambda is not None:
        overrides['ucb_lambda'] = args.deploy_lambda
    if args.num_candidates is not None:
        if args.num_candidates < 1:
            raise SystemExit('evaluate: --num-candidates must be >= 1')
        overrides['num_candidates'] = args.num_candidates
    shield = shield_from(args, checkpoint)
    if shield is not None:
        agent = ShieldedAgent(agent, shield)
    flight_logger = FlightLogger() if args.flight_log else None
    result = evaluate_agent(agent, str(args.checkpoint), checkpoint['algorithm'],
                            training_seed, args.episodes, args.extreme_episodes, args.seed,
                            overrides, args.record, args.heavy_episodes, flight_logger)
    if flight_logger is not None:
        save_flight_log(flight_logger.log(), args.flight_log)
    result['shield'] = None if shield is None else vars(shield)
    keep_episode_rows(result, args.episode_rows)
    output = args.output or args.checkpoint.with_name('evaluation.json')
    output.write_text(json.dumps(result, indent=1) + '\n')
    print(format_table(f"Variable landing conditions ({checkpoint['algorithm']}, "
                       f'{args.episodes} episodes)', result['variable'], result['parameters']))
    print()
    print(format_table(f"Extreme landing conditions ({checkpoint['algorithm']}, "
                       f'{args.extreme_episodes} episodes)', result['extreme'],
                       result['parameters']))
    if 'heavy' in result:
        print()
        print(format_table(f"Heavy lander in extreme wind ({checkpoint['algorithm']}, "
                           f'{args.heavy_episodes} episodes)', result['heavy'],
                           result['parameters']))
    print(f'\nevaluate: wrote {output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
