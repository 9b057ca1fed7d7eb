# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A public peer on this package's environment: Stable-Baselines3 TD3 with our TD3's settings.

    python scripts/sb3_peer.py --seed 0       # 1000 episodes, then 500 + 500 evaluation episodes
    python scripts/sb3_peer.py --seed 0 --validate-every 50 --validation-episodes 50 \
        --until-safe                          # validated as `train` validates ours (below)

It answers whether our TD3 is as good as the one people use. SB3 2.9.2's TD3 is trained on
`ua2mdc/WindyLunarLander-v0` (the Table I schedule) with the settings of our TD3Config: 2 x 256
networks, learning rate 5e-4, batch 128, Gaussian action noise 0.1, learning starts 128,
gamma 0.99, tau 0.005, policy delay 2, target noise 0.2 clipped at 0.5, 1 update per step, a
1,000,000 replay memory, 1 torch thread. The env is seeded once with the run's seed, as `train`
seeds ours, so a seed meets the same wind conditions in the same episodes as our runs of it.

Writes results/runs/sb3_td3_seed<k>/ as our runs write theirs: train.log (progress),
episodes.csv (train's columns; the ones SB3 does not report are empty), config.json,
final.zip (the SB3 model) and evaluation.json, made by `evaluate`'s own code
(ua2mdc_ros.tools.evaluate.evaluate_agent: the same episodes, seeds and summary) through a thin
adapter. Resumable as our runs are: every --save-every episodes, and when SIGINT or SIGTERM
stops it at the end of an episode, it saves resume.zip (the model and its optimisers) and
resume.pt (the filled replay memory, every generator SB3 and the env draw from, the env's
generators before its last reset); `--resume` continues as if it had not stopped, so a killed
run loses only the episodes since its last save. SB3's own stop (a callback returning False)
would drop that step's transition and update, so the run saves and stops instead before the
next step's action.

Validated (`--validate-every E`): SB3's own EvalCallback, as its users select a model, on our
validation episodes (ua2mdc_ros.tools.validation: V/2 variable-wind and V/2 extreme-wind episodes
on the validation seeds, the same episodes every time) every E training episodes and at the end. It
keeps its best model by mean return, SB3's rule, as best.zip; validation.csv has our columns for
every validation; `--until-safe` stops the run on our rule (SAFE_IN_A_ROW safe validations in a
row); the best model is then scored on the selection episodes (evaluation_selection.json) instead
of the evaluation ones, as our validated runs are. Needs the bench extra (requirements-bench.txt).
"""

import argparse
import json
import os
from pathlib import Path
import random
import sys
import time
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.config import TD3Config  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from policies.decisions import DecisionDiagnostics  # noqa: E402
from sim_bridge.episode_seeds import (episode_seed, SELECTION_EPISODES,  # noqa: E402
                                      SELECTION_SEED, TEST_EPISODES, TEST_SEED, VALIDATION_SEED)
import torch  # noqa: E402
from ua2mdc_ros.logs.training_log import CsvLog  # noqa: E402
from ua2mdc_ros.runtime.validation_rule import (FIELDS as VALIDATION_FIELDS, score,  # noqa: E402
                                                Validation, ValidationTracker)
from ua2mdc_ros.tools.cli import one_line_errors, StopRequest  # noqa: E402
from ua2mdc_ros.tools.evaluate import (DEFAULT_EPISODES, DEFAULT_EVAL_SEED, evaluate_agent,  # noqa
                                       keep_episode_rows)
from ua2mdc_ros.tools.train import build_parser as train_parser  # noqa: E402
from ua2mdc_ros.tools.train import env_generators, LOG_FIELDS  # noqa: E402

SCENARIOS = ('variable', 'extreme')   # a validation's halves, in the order `validate` flies them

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


def stoppable_td3():
    """Return SB3's TD3 with a save and a stop that take effect before the next step's action."""
    from stable_baselines3 import TD3
    from stable_baselines3.common.type_aliases import RolloutReturn

    class StoppableTD3(TD3):
        stop_requested = False
        save_requested = False
        write_resume = None     # writes the resume files; set by main

        def _excluded_save_params(self):
            return [*super()._excluded_save_params(), 'write_resume']   # holds open files

        def collect_rollouts(self, *args, **kwargs):
            # the finished episode's last transition is stored and learned from; nothing of
            # the next step has happened (no action drawn, no env step)
            if self.save_requested:
                self.save_requested = False
                self.write_resume()
            if self.stop_requested:
                return RolloutReturn(0, 0, continue_training=False)
            return super().collect_rollouts(*args, **kwargs)
    return StoppableTD3


def make_model(env, seed: int, config: TD3Config):
    from stable_baselines3.common.noise import NormalActionNoise
    dim = env.action_space.shape[0]
    # our exploration noise is in unit actions; the lander's bounds are [-1, 1], so the same
    noise = NormalActionNoise(np.zeros(dim), config.exploration_noise * np.ones(dim))
    return stoppable_td3()(
        'MlpPolicy', env, learning_rate=config.actor_lr, buffer_size=config.buffer_size,
        learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
        gamma=config.gamma, train_freq=1, gradient_steps=1, action_noise=noise,
        policy_delay=config.policy_delay, target_policy_noise=config.target_policy_noise,
        target_noise_clip=config.target_noise_clip,
        policy_kwargs={'net_arch': list(config.hidden_sizes)}, seed=seed, device='cpu',
        verbose=0)


def lander_of(env):
    """Return the WindyLunarLander inside gym.make's wrappers (it owns the schedule)."""
    while not hasattr(env, 'schedule'):
        env = env.env
    return env


def recording_resets(env):
    """Return env wrapped so that it keeps its generators' state from before each reset."""
    import gymnasium as gym

    class RecordingResets(gym.Wrapper):
        before_reset = None

        def reset(self, **kwargs):
            self.before_reset = env_generators(lander_of(self.env))
            return self.env.reset(**kwargs)
    return RecordingResets(env)


def restore_generators(env, state: dict) -> None:
    lander = lander_of(env)
    lander.unwrapped.np_random.bit_generator.state = state['env_rng']
    lander.schedule.rng.bit_generator.state = state['schedule_rng']


def save_resume(out: Path, model, env, logger, validator=None) -> None:
    """Write resume.zip and resume.pt at an episode's end (the env has just been reset)."""
    import torch
    buffer = model.replay_buffer
    filled = buffer.buffer_size if buffer.full else buffer.pos
    # each file written aside and renamed into place, so a kill never leaves half a file;
    # a pair that does not match is refused at resume (the next episode's first observation)
    model.save(out / 'resume.zip.tmp')
    torch.save({
        'buffer': {name: getattr(buffer, name)[:filled].copy() for name in
                   ('observations', 'next_observations', 'actions', 'rewards', 'dones',
                    'timeouts')},
        'buffer_pos': buffer.pos, 'buffer_full': buffer.full,
        'torch_rng': torch.get_rng_state(), 'numpy_rng': np.random.get_state(),
        'python_rng': random.getstate(),
        'action_space_rng': model.action_space.np_random.bit_generator.state,
        'env_before_reset': env.before_reset, 'last_obs': model._last_obs,
        'episodes_done': logger.done, 'wall_time_s': logger.elapsed(),
        'validation': None if validator is None else validator.state_dict()},
        out / 'resume.pt.tmp')
    os.replace(out / 'resume.zip.tmp', out / 'resume.zip')
    os.replace(out / 'resume.pt.tmp', out / 'resume.pt')


def load_resume(out: Path, env):
    """Return the model of resume.zip with everything of resume.pt restored, and that state."""
    import torch
    model = stoppable_td3().load(out / 'resume.zip', env=env, device='cpu')
    state = torch.load(out / 'resume.pt', weights_only=False)   # our own file, not a download
    buffer = model.replay_buffer
    for name, values in state['buffer'].items():
        getattr(buffer, name)[:len(values)] = values
    buffer.pos, buffer.full = state['buffer_pos'], state['buffer_full']
    vec_env = model.get_env()
    vec_env._seeds = [None]                 # load() seeded the next reset; this one must not
    restore_generators(vec_env.envs[0], state['env_before_reset'])
    first = vec_env.reset()                 # the next episode's start, as the run had it
    if not np.array_equal(first, state['last_obs']):
        raise ValueError(f'{out}/resume.pt does not continue resume.zip (the next episode '
                         'starts elsewhere): start the run afresh')
    model._last_obs = first                 # load() drops it; learn() would reset again
    model.stop_requested = False            # saved with the model as it stopped
    # load() reseeded every generator from the seed; put each back where the run left it
    torch.set_rng_state(state['torch_rng'])
    np.random.set_state(state['numpy_rng'])
    random.setstate(state['python_rng'])
    model.action_space.np_random.bit_generator.state = state['action_space_rng']
    return model, state


def episode_logger(path: Path, episodes: int, progress, stop: StopRequest, stop_after: int,
                   save_every: int, done: int = 0, elapsed: float = 0.0):
    """Return an SB3 callback: a row of episodes.csv per episode; saves and stops after one."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLogger(BaseCallback):
        def _on_training_start(self):
            # a killed run's rows after its last save are dropped: the resumed run flies them
            self.log = CsvLog(path, LOG_FIELDS, done)
            self.done = done
            self.started = time.monotonic() - elapsed

        def elapsed(self) -> float:
            return time.monotonic() - self.started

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
                       'wall_time_s': f'{self.elapsed():.2f}',
                       'total_steps': self.num_timesteps,
                       'updates': self.model._n_updates}
                self.log.write(row)
                progress(row)
                if self.done >= episodes or stop.requested or self.done == stop_after:
                    self.model.stop_requested = True
                elif self.done % save_every == 0:
                    self.model.save_requested = True
            return True

        def _on_training_end(self):
            self.log.close()
    return EpisodeLogger()


def validation_episodes(per_scenario: int, seed: int = VALIDATION_SEED):
    """
    Return an env that flies our validation episodes in order, from the first at each restart().

    Episode k of a scenario is reset with the seed `validate` gives it, on envs built afresh at
    each restart, so every validation flies the same episodes as ours does; `records` holds
    each finished episode's info, as attributes (ua2mdc_ros.tools.validation.score reads them).
    """
    import gymnasium as gym
    from sim_bridge.windy_lander import WindyLunarLander

    class ValidationEpisodes(gym.Env):
        def __init__(self):
            self.plan = [(scenario, episode_seed(seed + offset, k))
                         for offset, scenario in enumerate(SCENARIOS)
                         for k in range(per_scenario)]
            self.restart()
            self.observation_space = self.envs['variable'].observation_space
            self.action_space = self.envs['variable'].action_space

        def restart(self):
            self.envs = {scenario: WindyLunarLander(scenario) for scenario in SCENARIOS}
            self.next, self.records, self.current = 0, [], None

        def reset(self, *, seed=None, options=None):
            scenario, episode = self.plan[self.next % len(self.plan)]  # SB3 resets once more
            self.next += 1
            self.current = self.envs[scenario]
            return self.current.reset(seed=episode)

        def step(self, action):
            obs, reward, terminated, truncated, info = self.current.step(action)
            if terminated or truncated:   # scored as our validation scores its records
                self.records.append(SimpleNamespace(**info))
            return obs, reward, terminated, truncated, info
    return ValidationEpisodes()


def episode_validation(out: Path, every: int, per_scenario: int, budget: int, until_safe: bool,
                       progress, state: dict = None):
    """
    Return SB3's EvalCallback, run every `every` training episodes and at the budget's end.

    It evaluates (SB3's evaluate_policy, deterministic) on validation_episodes and keeps its best
    model by mean return in out/best_model.zip; each validation also goes to validation.csv and
    to the progress log, and with until_safe the run stops after SAFE_IN_A_ROW safe ones.
    state: a resumed run's (state_dict()).
    """
    from stable_baselines3.common.callbacks import EvalCallback

    class EpisodeValidation(EvalCallback):
        def __init__(self):
            # eval_freq 1: _on_step below calls the evaluation only when it is due
            super().__init__(validation_episodes(per_scenario), n_eval_episodes=2 * per_scenario,
                             eval_freq=1, best_model_save_path=str(out), deterministic=True,
                             warn=False)
            self.episodes, self.tracker = 0, ValidationTracker()
            if state is not None:
                self.episodes, self.best_mean_reward = state['episodes'], state['best_mean_reward']
                self.tracker.load_state_dict(state['tracker'])
            # a killed run's rows after its last save are dropped: the resumed run flies them
            self.log = CsvLog(out / 'validation.csv', VALIDATION_FIELDS, self.episodes)

        def _on_step(self) -> bool:
            self.episodes += int(sum(self.locals['dones']))
            if not any(self.locals['dones']) or not (self.episodes % every == 0 or
                                                     self.episodes == budget):
                return True
            self.eval_env.env_method('restart')
            best_before = self.best_mean_reward
            super()._on_step()
            infos = self.eval_env.get_attr('records')[0]
            validation = Validation(self.episodes, per_scenario, score(infos[:per_scenario]),
                                    score(infos[per_scenario:2 * per_scenario]))
            self.tracker.add(validation)
            self.log.write(validation.row(best=self.best_mean_reward > best_before))
            progress(f'validation after episode {self.episodes}: {validation.summary()}')
            if until_safe and self.tracker.safe_enough:
                progress(f'safe in {self.tracker.safe_in_a_row} validations in a row: stopping')
                self.model.stop_requested = True
            return True

        def state_dict(self) -> dict:
            return {'episodes': self.episodes, 'best_mean_reward': self.best_mean_reward,
                    'tracker': self.tracker.state_dict()}

        def _on_training_end(self):
            self.log.close()
    return EpisodeValidation()


def fly_test_episodes(out: Path) -> int:
    """Score a validated run's best.zip and final.zip on the test episodes, once each."""
    seed = json.loads((out / 'config.json').read_text())['seed']
    for name, output in (('best.zip', 'evaluation_test.json'),
                         ('final.zip', 'evaluation_test_final.json')):
        if (out / output).exists():   # test episodes are flown once, never again
            print(f'sb3_peer: {output} exists; {name} is not flown again')
            continue
        if not (out / name).exists():
            raise SystemExit(f'sb3_peer: --test needs a validated run in {out} (no {name})')
        model = stoppable_td3().load(out / name, device='cpu')
        result = keep_episode_rows(evaluate_agent(SB3Policy(model), str(out / name), 'sb3_td3',
                                                  seed, TEST_EPISODES, TEST_EPISODES,
                                                  TEST_SEED, {}), 'outcomes')
        (out / output).write_text(json.dumps(result, indent=1) + '\n')
        variable, extreme = result['variable'], result['extreme']
        print(f'sb3_peer: {name} on the test episodes: variable {variable["crashes"]} crashes / '
              f'{variable["successes"]} successes, extreme {extreme["crashes"]} / '
              f'{extreme["successes"]} of {TEST_EPISODES} ({output})')
    return 0


@one_line_errors('sb3_peer')
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--episodes', type=int, default=1000)
    parser.add_argument('--eval-episodes', type=int, default=DEFAULT_EPISODES,
                        help='variable-wind and extreme-wind evaluation episodes each')
    parser.add_argument('--output-dir', type=Path, default=None,
                        help='default: results/runs/sb3_td3_seed<seed>')
    parser.add_argument('--resume', action='store_true',
                        help='continue the run in --output-dir from its resume.zip / resume.pt')
    parser.add_argument('--stop-after', type=int, default=0,
                        help='stop resumably after this many episodes in all (0: never)')
    parser.add_argument('--save-every', type=int,
                        default=train_parser().get_default('checkpoint_every'),
                        help="save the resume files this often (episodes; train's default)")
    parser.add_argument('--validate-every', type=int, default=0, metavar='E',
                        help="validate with SB3's EvalCallback every E training episodes and "
                        'at the end, keeping best.zip (0: never)')
    parser.add_argument('--validation-episodes', type=int,
                        default=train_parser().get_default('validation_episodes'), metavar='V',
                        help='episodes per validation: V/2 variable-wind and V/2 extreme-wind')
    parser.add_argument('--selection-episodes', type=int, default=SELECTION_EPISODES,
                        help="validated: best.zip's selection episodes per scenario")
    parser.add_argument('--test', action='store_true',
                        help="a validated run's best.zip and final.zip, each on the test "
                        'episodes (evaluation_test.json, evaluation_test_final.json)')
    parser.add_argument('--until-safe', action='store_true',
                        help="stop once validations are safe as train's --until-safe says")
    args = parser.parse_args(argv)
    if args.until_safe and not args.validate_every:
        raise SystemExit('sb3_peer: --until-safe needs --validate-every')
    if args.validate_every and (args.validation_episodes < 2 or args.validation_episodes % 2):
        raise SystemExit('sb3_peer: --validation-episodes must be an even number >= 2')
    try:
        import stable_baselines3
    except ImportError:
        raise SystemExit('sb3_peer: needs stable-baselines3 (pip install -r '
                         'requirements-bench.txt)') from None
    import gymnasium as gym

    import sim_bridge.windy_lander  # noqa: F401 -- registers the environment
    configure_cpu(1)
    out = args.output_dir or ROOT / 'results' / 'runs' / f'sb3_td3_seed{args.seed}'
    if args.test:
        return fly_test_episodes(out)
    out.mkdir(parents=True, exist_ok=True)
    config = TD3Config()
    env = recording_resets(gym.make(sim_bridge.windy_lander.ENV_ID))
    if args.resume:
        if not (out / 'resume.pt').exists():
            raise SystemExit(f'sb3_peer: --resume given but {out}/resume.pt does not exist')
        model, state = load_resume(out, env)
        done, elapsed = state['episodes_done'], state['wall_time_s']
        validation_state = state.get('validation')
    else:
        env.reset(seed=args.seed)   # seeds the wind schedule as train does; SB3 seeds it again
        model = make_model(env, args.seed, config)
        done, elapsed, validation_state = 0, 0.0, None
        (out / 'config.json').write_text(json.dumps({
            'algorithm': 'sb3_td3', 'seed': args.seed, 'episodes': args.episodes,
            'validate_every': args.validate_every,
            'validation_episodes': args.validation_episodes if args.validate_every else 0,
            'until_safe': args.until_safe,
            'stable_baselines3': stable_baselines3.__version__, 'torch_threads': 1,
            'config': {k: getattr(config, k) for k in PEER_SETTINGS},
            'parameter_count': SB3Policy(model).parameter_count()}, indent=1) + '\n')
    log = (out / 'train.log').open('a')
    if args.resume:
        log.write(f'sb3_peer: resuming {out} at episode {done}\n')

    def progress(row):
        if int(row['episode']) % 10 == 0 or int(row['episode']) == args.episodes:
            log.write(f"episode {row['episode']}/{args.episodes} | return {row['return']} | "
                      f"{row['outcome']} | {row['total_steps']} steps\n")
            log.flush()

    def say(line):
        log.write(line + '\n')
        log.flush()

    stop = StopRequest()
    logger = episode_logger(out / 'episodes.csv', args.episodes, progress, stop,
                            args.stop_after, args.save_every, done, elapsed)
    validator = None if not args.validate_every else episode_validation(
        out, args.validate_every, args.validation_episodes // 2, args.episodes, args.until_safe,
        say, validation_state)
    model.write_resume = lambda: save_resume(out, model, env, logger, validator)
    try:
        model.learn(total_timesteps=10 ** 9, reset_num_timesteps=not args.resume,
                    callback=logger if validator is None else [logger, validator])
    finally:
        stop.restore()
    finished = logger.done >= args.episodes or (
        validator is not None and args.until_safe and validator.tracker.safe_enough)
    if not finished:
        save_resume(out, model, env, logger, validator)
        log.write(f'sb3_peer: stopped after episode {logger.done}; continue with --resume\n')
        log.close()
        return 130
    model.save(out / 'final.zip')
    for name in ('resume.zip', 'resume.pt'):
        (out / name).unlink(missing_ok=True)
    env.close()
    if validator is None:
        scored, checkpoint = model, out / 'final.zip'
        output, episodes, seed = 'evaluation.json', args.eval_episodes, DEFAULT_EVAL_SEED
    else:   # the best model, on the selection episodes; test episodes come after the choice
        checkpoint = out / 'best.zip'
        os.replace(out / 'best_model.zip', checkpoint)
        scored = stoppable_td3().load(checkpoint, device='cpu')
        output, episodes, seed = 'evaluation_selection.json', args.selection_episodes, \
            SELECTION_SEED
    result = evaluate_agent(SB3Policy(scored), str(checkpoint), 'sb3_td3', args.seed,
                            episodes, episodes, seed, {})
    (out / output).write_text(json.dumps(result, indent=1) + '\n')
    log.write(f"evaluation: variable {result['variable']['crashes']} crashes / "
              f"{result['variable']['successes']} successes, extreme "
              f"{result['extreme']['crashes']} / {result['extreme']['successes']} of "
              f'{episodes} ({output})\n')
    log.close()
    print(f'sb3_peer: wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
