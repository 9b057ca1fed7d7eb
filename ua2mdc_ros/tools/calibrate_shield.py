# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Calibrate a checkpoint's uncertainty shield (policies/safety/shield.py) from its own flights.

    ros2 run ua2mdc_ros calibrate_shield runs/ua2mdc_seed0/final.pt   # 20 flights, 0.95 quantile
    python -m ua2mdc_ros.tools.calibrate_shield runs/ua2mdc_seed0/final.pt   # the same

Flies `episodes` variable-wind landings (the training conditions, Table I) in deployment mode,
on calibration seeds of their own (CALIBRATION_SEED: disjoint from training seeds and from the
evaluation seeds), and writes the `quantile` of the epistemic spread of every decision into
the checkpoint's metadata (shield_threshold, with how it was obtained). policy_node and
`evaluate --shield` read it from there; both take another threshold if given one.
"""

import argparse
import sys

import numpy as np
from policies.cpu import configure_cpu
from policies.files.checkpoint import (agent_from_checkpoint, atomic_write_bytes, read_checkpoint,
                                       to_bytes, validate_checkpoint)
from policies.registry import algorithm_spec
from policies.safety.shield import THRESHOLD_KEY
from sim_bridge.episode_seeds import episode_seed, SHIELD_CALIBRATION_SEED as CALIBRATION_SEED
from sim_bridge.rollout import run_episode
from sim_bridge.windy_lander import WindyLunarLander
import torch
from ua2mdc_ros.tools.cli import one_line_errors
from ua2mdc_ros.tools.evaluate import DEFAULT_EVAL_SEED

DEFAULT_QUANTILE = 0.95
DEFAULT_EPISODES = 20


class SpreadLog:
    """A run_episode observer: the epistemic spread of every decision."""

    def __init__(self):
        self.spreads = []

    def on_reset(self, obs, info) -> None:
        pass

    def on_step(self, obs, action, diagnostics, *rest) -> None:
        self.spreads.append(diagnostics.epistemic_std)


def calibration_spreads(agent, episodes: int, seed: int = CALIBRATION_SEED) -> np.ndarray:
    """Return every deployed decision's epistemic spread over `episodes` variable-wind flights."""
    env = WindyLunarLander('variable')
    log = SpreadLog()
    for episode in range(episodes):
        this_seed = episode_seed(seed, episode)
        torch.manual_seed(this_seed)
        run_episode(env, agent, explore=False, learn=False, seed=this_seed, observer=log)
    env.close()
    return np.asarray(log.spreads)


@one_line_errors('calibrate_shield')
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='calibrate_shield', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoint')
    parser.add_argument('--quantile', type=float, default=DEFAULT_QUANTILE)
    parser.add_argument('--episodes', type=int, default=DEFAULT_EPISODES)
    parser.add_argument('--seed', type=int, default=CALIBRATION_SEED)
    args = parser.parse_args(argv)
    if not 0.0 < args.quantile < 1.0 or args.episodes < 1:
        raise ValueError('--quantile must lie in (0, 1) and --episodes be >= 1')
    if args.seed in (DEFAULT_EVAL_SEED, DEFAULT_EVAL_SEED + 1, DEFAULT_EVAL_SEED + 2):
        raise ValueError(f'calibration seed {args.seed} is an evaluation seed')
    configure_cpu(1)
    checkpoint = read_checkpoint(args.checkpoint)
    if not algorithm_spec(checkpoint['algorithm']).risk_aware:
        raise ValueError(f"the shield needs a ua2mdc checkpoint, not {checkpoint['algorithm']}")
    agent = agent_from_checkpoint(checkpoint, seed=args.seed, buffer_size=1)
    spreads = calibration_spreads(agent, args.episodes, args.seed)
    threshold = float(np.quantile(spreads, args.quantile))
    checkpoint['metadata'] = {**checkpoint.get('metadata', {}), THRESHOLD_KEY: threshold,
                              'shield_calibration': {'quantile': args.quantile,
                                                     'episodes': args.episodes,
                                                     'seed': args.seed,
                                                     'decisions': int(spreads.size)}}
    validate_checkpoint(checkpoint)
    atomic_write_bytes(args.checkpoint, to_bytes(checkpoint))
    print(f'calibrate_shield: threshold {threshold:.4g} (the {args.quantile:g} quantile of '
          f'{spreads.size} decisions in {args.episodes} variable-wind flights) written to '
          f'{args.checkpoint}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
