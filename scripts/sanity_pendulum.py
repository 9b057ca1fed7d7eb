# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Sanity check that a learner learns at all: Pendulum-v1, seed 0, one update per step.

    python scripts/sanity_pendulum.py ua2mdc 12000 > results/sanity_pendulum/ua2mdc.log

Prints the mean return of the last 5 episodes every 5 episodes (1000 steps).
"""

from pathlib import Path
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies import make_agent, seed_everything, Transition  # noqa: E402
import torch  # noqa: E402


def main(algorithm: str, steps: int) -> int:
    torch.set_num_threads(1)
    seed_everything(0)
    env = gym.make('Pendulum-v1')
    agent = make_agent(algorithm, 3, env.action_space.low, env.action_space.high, seed=0)
    obs, _ = env.reset(seed=0)
    episode_return, returns, started = 0.0, [], time.time()
    for step in range(steps):
        action, _ = agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
        agent.train_step()
        episode_return += reward
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
            if len(returns) % 5 == 0:
                print(algorithm, step + 1, 'last5 mean', np.mean(returns[-5:]),
                      f'{time.time() - started:.0f}s', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1], int(sys.argv[2])))
