# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A public peer on this package's environment: Stable-Baselines3 TD3 with our TD3's settings.

    python scripts/sb3_peer.py --seed 0       # 1000 episodes, then 500 + 500 evaluation episodes

It answers whether our TD3 is as good as the one people use. SB3 2.9.2's TD3 is trained on
`ua2mdc/WindyLunarLander-v0` (the Table I schedule) with the settings of our TD3Config: 2 x 256
networks, learning rate 5e-4, batch 128, Gaussian action noise 0.1, learning starts 128,
gamma 0.99, tau 0.005, policy delay 2, target noise 0.2 clipped at 0.5, 1 update per step, a
1,000,000 replay memory, 1 torch thread. The env is seeded once with the run's seed, as `train`
seeds ours, so a seed meets the same wind conditions in the same episodes as our runs of it.

Writes results/runs/sb3_td3_seed<k>/ as our runs write theirs: train.log (progress),
episodes.csv (train's columns; the ones SB3 does not report are empty), config.json,
final.zip (the SB3 model) and evaluation.json, made by `evaluate`'s own code
(ua2mdc_ros.evaluate.evaluate_agent: the same episodes, seeds and summary) through a thin
adapter. Not resumable: SB3's learn loop cannot stop at an episode's end and continue later
as one run (its stop drops that step's transition and update), so an interrupted run restarts.
Needs the bench extra (requirements-bench.txt).
"""

import argparse
import csv
import json
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.config import TD3Config  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from policies.diagnostics import DecisionDiagnostics  # noqa: E402
import torch  # noqa: E402
from ua2mdc_ros.evaluate import DEFAULT_EPISODES, DEFAULT_EVAL_SEED, evaluate_agent  # noqa
from ua2mdc_ros.train import LOG_FIELDS  # noqa: E402

# our TD3Config's settings that the peer takes over, recorded in its config.json
PEER_SETTINGS = ('buffer_size', 'gamma', 'hidden_sizes', 'batch_size', 'actor_lr', 'critic_lr',
                 'policy_delay', 'target_policy_noise', 'target_noise_clip',
                 'exploration_noise', 'tau', 'learning_starts')


class SB3Policy:
    """
    Evaluate's agent interface over an SB3 TD3 model.

    The deterministic actor, and the twin critics' mean and std of Q as the decision's terms (as
    our TD3 reports them).
    """

    algorithm = 'sb3_td3'

    def __init__(self, model):
        self.model = model

    def act(self, obs, explore: bool = False, **_):
        action, _ = self.model.predict(obs, deterministic=not explore)
        policy = self.model.policy
        with torch.no_grad():
            obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
            scaled = torch.as_tensor(policy.scale_action(action), dtype=torch.float32)
            q = torch.cat(policy.critic(obs_t, scaled.unsqueeze(0)), dim=1)[0]
        mean, std = float(q.mean()), float(q.std(unbiased=False))
        return action, DecisionDiagnostics(mean, std, mean, 0.0, 0.0, 1.0, 0.0)

    def parameter_count(self) -> int:
        policy = self.model.policy
        return sum(p.numel() for module in (policy.actor, policy.critic)
                   for p in module.parameters())


def make_model(env, seed: int, config: TD3Config):
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise
    dim = env.action_space.shape[0]
    # our exploration noise is in unit actions; the lander's bounds are [-1, 1], so the same
    noise = NormalActionNoise(np.zeros(dim), config.exploration_noise * np.ones(dim))
    return TD3('MlpPolicy', env, learning_rate=config.actor_lr,
               buffer_size=config.buffer_size, learning_starts=config.learning_starts,
               batch_size=config.batch_size, tau=config.tau, gamma=config.gamma,
               train_freq=1, gradient_steps=1, action_noise=noise,
               policy_delay=config.policy_delay,
               target_policy_noise=config.target_policy_noise,
               target_noise_clip=config.target_noise_clip,
               policy_kwargs={'net_arch': list(config.hidden_sizes)}, seed=seed, device='cpu',
               verbose=0)


def episode_logger(path: Path, episodes: int, progress):
    """Return an SB3 callback: a row of episodes.csv per episode; stops after `episodes`."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLogger(BaseCallback):
        def _on_training_start(self):
            self.file = path.open('w', newline='')
            self.writer = csv.DictWriter(self.file, fieldnames=LOG_FIELDS)
            self.writer.writeheader()
            self.done = 0
            self.started = time.monotonic()

        def _on_step(self) -> bool:
            for info, finished in zip(self.locals['infos'], self.locals['dones']):
                if not finished:
                    continue
                self.done += 1
                row = {'episode': self.done, 'return': f"{info['episode_return']:.3f}",
                       'steps': info['episode_steps'], 'outcome': info['outcome'],
                       'success': int(info['success']),
                       'wind_power': f"{info['wind_power']:.4f}",
                       'turbulence_power': f"{info['turbulence_power']:.4f}",
                       'wall_time_s': f'{time.monotonic() - self.started:.2f}',
                       'total_steps': self.num_timesteps,
                       'updates': self.model._n_updates}
                self.writer.writerow(row)
                self.file.flush()
                progress(row)
            return self.done < episodes

        def _on_training_end(self):
            self.file.close()
    return EpisodeLogger()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--episodes', type=int, default=1000)
    parser.add_argument('--eval-episodes', type=int, default=DEFAULT_EPISODES,
                        help='variable-wind and extreme-wind evaluation episodes each')
    parser.add_argument('--output-dir', type=Path, default=None,
                        help='default: results/runs/sb3_td3_seed<seed>')
    args = parser.parse_args(argv)
    try:
        import stable_baselines3
    except ImportError:
        raise SystemExit('sb3_peer: needs stable-baselines3 (pip install -r '
                         'requirements-bench.txt)') from None
    import gymnasium as gym
    import sim_bridge.windy_lander  # noqa: F401 -- registers the environment
    configure_cpu(1)
    out = args.output_dir or ROOT / 'results' / 'runs' / f'sb3_td3_seed{args.seed}'
    out.mkdir(parents=True, exist_ok=True)
    config = TD3Config()
    env = gym.make(sim_bridge.windy_lander.ENV_ID)
    env.reset(seed=args.seed)   # seeds the wind schedule as train does; SB3 seeds it again
    model = make_model(env, args.seed, config)
    (out / 'config.json').write_text(json.dumps({
        'algorithm': 'sb3_td3', 'seed': args.seed, 'episodes': args.episodes,
        'stable_baselines3': stable_baselines3.__version__, 'torch_threads': 1,
        'config': {k: getattr(config, k) for k in PEER_SETTINGS},
        'parameter_count': SB3Policy(model).parameter_count()}, indent=1) + '\n')
    log = (out / 'train.log').open('a')

    def progress(row):
        if int(row['episode']) % 10 == 0 or int(row['episode']) == args.episodes:
            log.write(f"episode {row['episode']}/{args.episodes} | return {row['return']} | "
                      f"{row['outcome']} | {row['total_steps']} steps\n")
            log.flush()
    model.learn(total_timesteps=10 ** 9, callback=episode_logger(out / 'episodes.csv',
                                                                 args.episodes, progress))
    model.save(out / 'final.zip')
    env.close()
    result = evaluate_agent(SB3Policy(model), str(out / 'final.zip'), 'sb3_td3', args.seed,
                            args.eval_episodes, args.eval_episodes, DEFAULT_EVAL_SEED, {})
    (out / 'evaluation.json').write_text(json.dumps(result, indent=1) + '\n')
    log.write(f"evaluation: variable {result['variable']['crashes']} crashes / "
              f"{result['variable']['successes']} successes, extreme "
              f"{result['extreme']['crashes']} / {result['extreme']['successes']} of "
              f'{args.eval_episodes}\n')
    log.close()
    print(f'sb3_peer: wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
