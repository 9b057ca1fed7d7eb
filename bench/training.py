# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Training throughput: environment steps per second with one gradient update per step.

Ours (UA2-MDC, TD3, DDPG) against Stable-Baselines3 TD3 / DDPG and sb3-contrib TQC
(5 critics x 16 quantiles), all 2x256, batch 128, lr 5e-4, on the windy Lunar Lander.
"""

import time

import numpy as np
from policies import make_agent, seed_everything, Transition
from sim_bridge.windy_lander import WindyLunarLander
import torch


class OursRunner:
    """Our agent in the same loop as `train` (act, step, store, train_step)."""

    def __init__(self, algorithm: str, seed: int = 0, precision: str = 'fp32'):
        seed_everything(seed)
        self.env = WindyLunarLander()
        self.agent = make_agent(algorithm, 8, self.env.action_space.low,
                                self.env.action_space.high, seed=seed)
        self.agent.set_precision(precision)
        self.obs, _ = self.env.reset(seed=seed)

    def run(self, steps: int) -> float:
        """Step `steps` env steps (with an update each) and return the seconds it took."""
        agent, env = self.agent, self.env
        started = time.perf_counter()
        obs = self.obs
        for _ in range(steps):
            action, _ = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
            agent.train_step()
            obs = next_obs
            if terminated or truncated:
                obs, _ = env.reset()
        self.obs = obs
        return time.perf_counter() - started

    def run_episode(self) -> int:
        """Step to the end of the current episode (an update each step); -> its steps."""
        agent, env, obs, steps = self.agent, self.env, self.obs, 0
        while True:
            action, _ = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
            agent.train_step()
            obs, steps = next_obs, steps + 1
            if terminated or truncated:
                self.obs, _ = env.reset()
                return steps


class SB3Runner:
    """A Stable-Baselines3 / sb3-contrib model, timed through its own learn()."""

    def __init__(self, name: str, seed: int = 0):
        from stable_baselines3 import DDPG, TD3
        from stable_baselines3.common.noise import NormalActionNoise
        env = WindyLunarLander()
        common = {'learning_rate': 5e-4, 'buffer_size': 1_000_000, 'batch_size': 128,
                  'learning_starts': 128, 'train_freq': 1, 'gradient_steps': 1, 'seed': seed,
                  'device': 'cpu', 'verbose': 0}
        noise = NormalActionNoise(np.zeros(2), 0.1 * np.ones(2))
        if name == 'sb3_td3':
            self.model = TD3('MlpPolicy', env, action_noise=noise,
                             policy_kwargs={'net_arch': [256, 256]}, **common)
        elif name == 'sb3_ddpg':
            self.model = DDPG('MlpPolicy', env, action_noise=noise,
                              policy_kwargs={'net_arch': [256, 256]}, **common)
        elif name == 'sb3_tqc':
            from sb3_contrib import TQC
            self.model = TQC('MlpPolicy', env, top_quantiles_to_drop_per_net=2,
                             policy_kwargs={'net_arch': [256, 256], 'n_critics': 5,
                                            'n_quantiles': 16}, **common)
        else:
            raise ValueError(name)
        self.first = True

    def run(self, steps: int) -> float:
        started = time.perf_counter()
        self.model.learn(total_timesteps=steps, reset_num_timesteps=self.first)
        self.first = False
        return time.perf_counter() - started


def make_runner(name: str):
    if name.startswith('sb3_'):
        return SB3Runner(name)
    return OursRunner(name)


PAIRS = (('ua2mdc', 'sb3_td3'), ('ua2mdc', 'sb3_tqc'), ('td3', 'sb3_td3'),
         ('ddpg', 'sb3_ddpg'))


def measure(threads: int, rounds: int, steps: dict, warmup: int, log=print) -> dict:
    """
    Alternating pairs.

    Each round times ours and the peer back to back, the order flipped every round, so machine
    drift hits both alike. Returns, per pair, a list of (ours steps/s, peer steps/s), one per
    round.
    """
    torch.set_num_threads(threads)
    runners = {}
    for name in sorted({n for pair in PAIRS for n in pair}):
        runners[name] = make_runner(name)
        runners[name].run(warmup)  # past learning_starts; warms caches and allocators
    results = {f'{ours}/{peer}': [] for ours, peer in PAIRS}
    for r in range(rounds):
        for ours, peer in PAIRS:
            rate = {}
            for name in ((ours, peer) if r % 2 == 0 else (peer, ours)):
                n = steps.get(name, steps['default'])
                rate[name] = n / runners[name].run(n)
            results[f'{ours}/{peer}'].append((rate[ours], rate[peer]))
            log(f'  threads {threads} round {r} {ours:7s} {rate[ours]:7.1f} steps/s | '
                f'{peer:8s} {rate[peer]:7.1f} steps/s | ratio {rate[ours] / rate[peer]:.2f}')
    return results
