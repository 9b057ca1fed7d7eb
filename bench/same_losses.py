# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Check that a speed change kept the maths.

A fixed-seed short training run of each algorithm in two checkouts gives the same losses (up to
float reassociation).

    python bench/same_losses.py OLD_CHECKOUT NEW_CHECKOUT [--episodes 3]
"""

import argparse
import json
import subprocess
import sys

RUN = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import torch
torch.set_num_threads(1)
from policies import Transition, make_agent, seed_everything
from sim_bridge.windy_lander import WindyLunarLander
out = {}
for algorithm in ('ua2mdc', 'td3', 'ddpg'):
    seed_everything(0)
    env = WindyLunarLander()
    agent = make_agent(algorithm, 8, env.action_space.low, env.action_space.high, seed=0)
    obs, _ = env.reset(seed=0)
    losses = []
    for step in range(int(sys.argv[2])):
        action, _ = agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
        metrics = agent.train_step()
        if metrics:
            losses.append(metrics['losses/critic'])
        obs = env.reset()[0] if terminated or truncated else next_obs
    out[algorithm] = losses
print(json.dumps(out))
"""


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('old')
    parser.add_argument('new')
    parser.add_argument('--steps', type=int, default=400)
    args = parser.parse_args()
    runs = [json.loads(subprocess.run([sys.executable, '-c', RUN, path, str(args.steps)],
                                      capture_output=True, text=True, check=True).stdout)
            for path in (args.old, args.new)]
    worst = 0.0
    for algorithm in runs[0]:
        old, new = runs[0][algorithm], runs[1][algorithm]
        diffs = [abs(a - b) / max(abs(a), 1e-12) for a, b in zip(old, new)]
        worst = max(worst, max(diffs))
        first_10 = max(diffs[:10])
        print(f'{algorithm}: {len(old)} updates, first loss {old[0]:.6g} vs {new[0]:.6g}, '
              f'largest relative difference in the first 10 updates {first_10:.2e}, '
              f'over all {max(diffs):.2e}')
    print(f'largest relative difference over all: {worst:.2e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
