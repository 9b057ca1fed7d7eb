# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
`train`: train UA2-MDC, TD3 or DDPG on the windy Lunar Lander, in-process.

    train --algorithm ua2mdc --seed 0 --episodes 1000 --output-dir runs/ua2mdc_seed0
    train --algorithm ua2mdc --seeds 0 1 2 3 4 --output-dir 'runs/ua2mdc_seed{seed}'

The second trains five seeds in one process (a population), each exactly as the first command
would train it alone, into its own folder. Writes to each output directory:
    episodes.csv          one row per episode (return, steps, outcome, wind, turbulence, time)
    config.json           the run's settings and hyperparameters
    checkpoints/episode_NNNN.pt   periodic checkpoints; final.pt at the end
    validation.csv        one row per validation (--validate-every; ua2mdc_ros.tools.validation)
    best.pt               the checkpoint of the best validation so far
    resume.pt             everything needed to continue an interrupted run (--resume)
With --until-safe the run stops early once validation is safe twice in a row; --episodes is then
the budget.
With --tensorboard DIR, the per-episode scalars also go to TensorBoard (same names as the
episodes.csv columns; see ua2mdc_ros.logs.training_log.SCALARS).
"""

import argparse
import contextlib
import dataclasses
import json
import os
from pathlib import Path
import sys
import time

from policies.cpu import configure_cpu, PRECISIONS, run_precision
from policies.files.checkpoint import (load_resume_state, make_agent, POLICY_NETWORKS,
                                       save_checkpoint, save_resume_state)
from policies.registry import (algorithm_names, algorithm_spec, config_meanings, default_config,
                               REGISTRY)
from policies.seeding import seed_everything
from sim_bridge.rollout import run_episode
from sim_bridge.windy_lander import SCENARIOS, WindyLunarLander
import torch
from ua2mdc_ros.logs.training_log import CsvLog, OutcomeWindow, TensorBoardLog
from ua2mdc_ros.runtime.validation_rule import (DEFAULT_VALIDATE_EVERY,
                                                DEFAULT_VALIDATION_EPISODES,
                                                FIELDS as VALIDATION_FIELDS, SAFE_IN_A_ROW,
                                                ValidationTracker)
from ua2mdc_ros.tools.cli import one_line_errors, StopRequest
from ua2mdc_ros.tools.progress import EpisodeProgress
from ua2mdc_ros.tools.validation import validate

LOG_FIELDS = ('episode', 'return', 'steps', 'outcome', 'success', 'wind_power',
              'turbulence_power', 'wall_time_s', 'total_steps', 'updates', 'epistemic_std',
              'critic_loss', 'actor_loss', 'cvar_mean', 'success_rate_100', 'crash_rate_100',
              'steps_per_s')


def hyperparameter_fields():
    """Every hyperparameter of any algorithm, as (name, type, help)."""
    fields = {}
    for cls in dict.fromkeys(spec.config_class for spec in REGISTRY.values()):
        for field in dataclasses.fields(cls):
            fields.setdefault(field.name, field)
    return fields


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='train', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--algorithm', choices=algorithm_names(), default='ua2mdc')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--seeds', type=int, nargs='+', default=None, metavar='SEED',
                        help='train these seeds in one process (a population), each in its '
                             'own --output-dir, written as a --seed run writes it')
    parser.add_argument('--episodes', type=int, default=1000,
                        help='training episodes (with --until-safe: the most it may run)')
    parser.add_argument('--output-dir', type=Path, default=None,
                        help='default: runs/<algorithm>_seed<seed>; {seed} in it is replaced '
                             'by the seed (needed with several --seeds)')
    parser.add_argument('--torch-threads', type=int, default=1,
                        help='torch intra-op threads (1 lets two runs share 2 cores)')
    parser.add_argument('--precision', choices=PRECISIONS, default='auto',
                        help="the updates' matmuls: bf16 where the CPU has native bf16 (auto), "
                        'or as asked; weights, losses and decisions stay float32. A resumed '
                        'run keeps its own')
    parser.add_argument('--scenario', choices=SCENARIOS, default='variable')
    parser.add_argument('--wind-power', type=float, default=None, help='with --scenario fixed')
    parser.add_argument('--turbulence-power', type=float, default=None,
                        help='with --scenario fixed')
    parser.add_argument('--checkpoint-every', type=int, default=50, help='episodes')
    parser.add_argument('--resume', action='store_true',
                        help='continue the run in --output-dir from its resume.pt')
    parser.add_argument('--overwrite', action='store_true',
                        help='start afresh in an --output-dir that holds a run (refused '
                             'otherwise, so a trained run is never overwritten by mistake)')
    parser.add_argument('--tensorboard', type=Path, default=None, metavar='DIR',
                        help='also log the per-episode scalars to TensorBoard event files')
    parser.add_argument('--validate-every', type=int, default=DEFAULT_VALIDATE_EVERY,
                        metavar='E', help='validate the policy every E training episodes and '
                        'at the end, keeping best.pt (0: never)')
    parser.add_argument('--validation-episodes', type=int, default=DEFAULT_VALIDATION_EPISODES,
                        metavar='V', help='episodes per validation: V/2 variable-wind and V/2 '
                        'extreme-wind (an even number)')
    parser.add_argument('--until-safe', action='store_true',
                        help=f'stop once {SAFE_IN_A_ROW} validations in a row are safe (no '
                        'crash, >= 90%% successes in each scenario), else after --episodes')
    group = parser.add_argument_group(
        'hyperparameters', 'defaults: Table II for ua2mdc, Fujimoto et al. for td3/ddpg')
    meanings = config_meanings()
    defaults = {algorithm: dataclasses.asdict(default_config(algorithm))
                for algorithm in algorithm_names()}
    for name, field in hyperparameter_fields().items():
        flag = '--' + name.replace('_', '-')
        shown = ', '.join(f'{algorithm} {values[name]}' for algorithm, values in defaults.items()
                          if name in values)
        text = f'{meanings.get(name, name)} (default: {shown})'.replace('%', '%%')
        if name == 'hidden_sizes':
            group.add_argument(flag, type=int, nargs='+', default=None, help=text)
        elif field.type is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                               help=text)
        else:
            group.add_argument(flag, type=field.type if field.type in (int, float) else float,
                               default=None, help=text)
    return parser


def config_from_args(args):
    overrides = {}
    for name in hyperparameter_fields():
        value = getattr(args, name)
        if value is not None:
            overrides[name] = tuple(value) if name == 'hidden_sizes' else value
    base = dataclasses.fields(algorithm_spec(args.algorithm).config_class)
    valid = {f.name for f in base}
    wrong = sorted(set(overrides) - valid)
    if wrong:
        raise SystemExit(f'train: {args.algorithm} has no hyperparameter(s) {wrong}')
    return default_config(args.algorithm, **overrides)


def env_generators(env) -> dict:
    """Return the env's own generators, saved beside the agent's in resume.pt."""
    return {'env_rng': env.unwrapped.np_random.bit_generator.state,
            'schedule_rng': env.schedule.rng.bit_generator.state}


def output_dir(args, seed: int) -> Path:
    """Return a seed's folder: --output-dir, {seed} filled in; runs/<algorithm>_seed<seed>."""
    if args.output_dir is None:
        return Path('runs') / f'{args.algorithm}_seed{seed}'
    return Path(str(args.output_dir).replace('{seed}', str(seed)))


def check_output_dir(args, out: Path) -> None:
    """Refuse, before any folder is written, a --resume without resume.pt or a run overwritten."""
    if args.resume:
        if not (out / 'resume.pt').exists():
            raise SystemExit(f"train: --resume given but {out / 'resume.pt'} does not exist")
        return
    existing = [n for n in ('final.pt', 'resume.pt', 'episodes.csv') if (out / n).exists()]
    if existing and not args.overwrite:
        raise SystemExit(f'train: {out} holds a run ({", ".join(existing)}): continue it with '
                         '--resume, or start afresh with --overwrite')


class SeedRun:
    """
    One seed's training run, in its own folder.

    Its env, agent, episodes.csv, checkpoints and resume.pt. The global torch generator (parameter
    noise, TD3's smoothing noise) is this run's own: its state is swapped in while the run
    flies, learns or saves, so the seeds of a population do not share one stream and each seed
    of a population is exactly that seed trained alone.
    """

    def __init__(self, args, seed: int, out: Path, label: str = ''):
        self.args, self.seed, self.out = args, seed, out
        self.label = label
        self.validation = ValidationTracker()
        out.mkdir(parents=True, exist_ok=True)
        self.env = env = WindyLunarLander(args.scenario, args.wind_power, args.turbulence_power)
        obs_dim = env.observation_space.shape[0]
        low, high = env.action_space.low.tolist(), env.action_space.high.tolist()
        self.resume_path = out / 'resume.pt'
        if args.resume:
            self.agent, state = load_resume_state(self.resume_path, seed)
            run = state['run']
            if run['algorithm'] != args.algorithm or run['seed'] != seed:
                raise SystemExit(f"train: {self.resume_path} is a {run['algorithm']} seed "
                                 f"{run['seed']} run")
            resumed_in = run.get('precision', 'fp32')   # runs from before: fp32
            env.reset(seed=seed)  # builds the world; the generators are then restored
            env.unwrapped.np_random.bit_generator.state = state['env_rng']
            env.schedule.rng.bit_generator.state = state['schedule_rng']
            self.done, self.total_steps = run['episodes'], run['total_steps']
            self.wall_before = run['wall_time_s']
            if 'validation' in run:
                self.validation.load_state_dict(run['validation'])
            print(f'train: resuming {out} at episode {self.done}', file=sys.stderr)
        else:
            seed_everything(seed)
            self.agent = make_agent(args.algorithm, obs_dim, low, high, config_from_args(args),
                                    seed)
            self.done, self.total_steps, self.wall_before = 0, 0, 0.0
            resumed_in = None
        try:
            self.precision, why = run_precision(args.precision, resumed_in)
        except ValueError as error:
            raise SystemExit(f'train: {self.resume_path}: {error}') from None
        print(f'train: precision {self.precision} ({why})', file=sys.stderr)
        self.agent.set_precision(self.precision)
        self.torch_rng = torch.get_rng_state()
        agent = self.agent
        settings = {
            'algorithm': args.algorithm, 'seed': seed, 'episodes': args.episodes,
            'scenario': args.scenario, 'wind_power': args.wind_power,
            'turbulence_power': args.turbulence_power, 'torch_threads': args.torch_threads,
            'precision': self.precision,
            'validate_every': args.validate_every,
            'validation_episodes': args.validation_episodes, 'until_safe': args.until_safe,
            'config': dataclasses.asdict(agent.config),
            'parameter_count': agent.parameter_count(), 'torch_version': torch.__version__,
        }
        (out / 'config.json').write_text(json.dumps(settings, indent=2) + '\n')
        print(f'train: {args.algorithm}, seed {seed}, {agent.parameter_count():,} trainable '
              f'parameters, {args.episodes} episodes, {self.precision} updates -> {out}',
              file=sys.stderr)
        self.log = CsvLog(out / 'episodes.csv', LOG_FIELDS, self.done)
        self.validation_log = CsvLog(out / 'validation.csv', VALIDATION_FIELDS, self.done) \
            if args.validate_every else None
        self.outcomes = OutcomeWindow()
        for row in self.log.kept_rows:
            self.outcomes.add(row['outcome'], row['success'] == '1')
        self.progress = EpisodeProgress(args.episodes, start=self.done, every=10, label=label)
        self.started = time.monotonic()
        self.saved_at = self.done if args.resume else None   # episodes when last saved

    @property
    def safe(self) -> bool:
        """--until-safe's bar is met: the run stops here."""
        return self.args.until_safe and self.validation.safe_enough

    @property
    def finished(self) -> bool:
        return self.done >= self.args.episodes or self.safe

    @contextlib.contextmanager
    def own_torch_generator(self):
        torch.set_rng_state(self.torch_rng)
        try:
            yield
        finally:
            self.torch_rng = torch.get_rng_state()

    def wall_time(self) -> float:
        return self.wall_before + time.monotonic() - self.started

    def fly_episode(self, tensorboard=None) -> None:
        """Train one episode, log its row, and checkpoint when due."""
        episode_started = time.monotonic()
        with self.own_torch_generator():
            # only the first reset is seeded: later episodes continue the env's own generator
            record = run_episode(self.env, self.agent, explore=True, learn=True,
                                 seed=self.seed if self.done == 0 else None)
        self.total_steps += record.steps
        self.outcomes.add(record.outcome, record.success)
        rates = self.outcomes.rates()
        self.done += 1
        row = {
            'episode': self.done, 'return': f'{record.episode_return:.3f}',
            'steps': record.steps, 'outcome': record.outcome, 'success': int(record.success),
            'wind_power': f'{record.wind_power:.4f}',
            'turbulence_power': f'{record.turbulence_power:.4f}',
            'wall_time_s': f'{self.wall_time():.2f}', 'total_steps': self.total_steps,
            'updates': self.agent.num_updates,
            'epistemic_std': f'{record.mean_epistemic_std:.5f}',
            'critic_loss': f"{record.metrics.get('losses/critic', float('nan')):.5f}",
            'actor_loss': f"{record.metrics.get('losses/actor', float('nan')):.5f}",
            'cvar_mean': f'{record.mean_cvar:.5f}',
            'success_rate_100': f"{rates['success_rate_100']:.2f}",
            'crash_rate_100': f"{rates['crash_rate_100']:.2f}",
            'steps_per_s': f'{record.steps / (time.monotonic() - episode_started):.1f}',
        }
        self.log.write(row)
        if tensorboard is not None:
            tensorboard.log(self.done, row)
        self.progress.update(record)
        every = self.args.validate_every
        if every and (self.done % every == 0 or self.done >= self.args.episodes):
            self.validate(tensorboard)
        if self.done % self.args.checkpoint_every == 0 or self.finished:
            self.save()

    def validate(self, tensorboard=None) -> None:
        """Fly the validation episodes (no learning); keep best.pt; note a safe streak."""
        result = validate(self.agent, self.done, self.args.validation_episodes)
        is_best = self.validation.add(result)
        if is_best:
            save_checkpoint(self.out / 'best.pt', self.agent, {
                **self.checkpoint_metadata(), 'validation': result.to_dict()}, POLICY_NETWORKS)
        self.validation_log.write(result.row(is_best))
        if tensorboard is not None:
            tensorboard.log_validation(self.done, result)
        best = self.validation.best
        streak = f', safe {self.validation.safe_in_a_row} in a row' if result.safe() else ''
        print(f'{self.label}validation after episode {self.done}: {result.summary()}{streak} '
              f'| best: episode {best.episode}', file=sys.stderr, flush=True)
        if self.safe:
            print(f'{self.label}train: validation safe {SAFE_IN_A_ROW} times in a row: '
                  f'stopping at episode {self.done}', file=sys.stderr, flush=True)

    def checkpoint_metadata(self) -> dict:
        return {'seed': self.seed, 'scenario': self.args.scenario, 'episodes': self.done,
                'total_steps': self.total_steps}

    def save(self) -> None:
        """Write the periodic checkpoint and the resume state, at an episode's end."""
        if self.saved_at == self.done:
            return
        self.saved_at = self.done
        save_checkpoint(self.out / 'checkpoints' / f'episode_{self.done:04d}.pt', self.agent,
                        self.checkpoint_metadata())
        with self.own_torch_generator():  # resume.pt holds this run's torch generator
            save_resume_state(self.resume_path, self.agent, {
                **env_generators(self.env), 'run': {
                    'algorithm': self.args.algorithm, 'seed': self.seed, 'episodes': self.done,
                    'total_steps': self.total_steps, 'wall_time_s': self.wall_time(),
                    'precision': self.precision,
                    'validation': self.validation.state_dict()}})

    def close(self) -> None:
        self.log.close()
        if self.validation_log is not None:
            self.validation_log.close()

    def finish(self) -> None:
        # the policy's networks only (targets are for training, which resume.pt continues)
        save_checkpoint(self.out / 'final.pt', self.agent, self.checkpoint_metadata(),
                        POLICY_NETWORKS)
        wall = self.wall_time()
        print(f'train: done, {self.total_steps} steps in {wall / 60:.1f} min '
              f'({self.total_steps / max(wall, 1e-9):.0f} steps/s overall); final checkpoint '
              f"{self.out / 'final.pt'}", file=sys.stderr)


@one_line_errors('train')
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    seeds = args.seeds or [args.seed]
    if len(set(seeds)) != len(seeds):
        raise SystemExit(f'train: --seeds repeats a seed: {seeds}')
    if len(seeds) > 1 and args.output_dir is not None and '{seed}' not in str(args.output_dir):
        raise SystemExit('train: with several --seeds, --output-dir needs {seed} in it '
                         '(for example runs/ua2mdc_seed{seed})')
    if len(seeds) > 1 and args.tensorboard is not None:
        raise SystemExit('train: --tensorboard logs one seed; give one --seed')
    if args.validate_every < 0 or (args.validate_every and (
            args.validation_episodes < 2 or args.validation_episodes % 2)):
        raise SystemExit('train: --validate-every must be >= 0 and --validation-episodes an '
                         'even number >= 2')
    if args.until_safe and not args.validate_every:
        raise SystemExit('train: --until-safe needs validation (--validate-every > 0)')
    os.environ.setdefault('OMP_NUM_THREADS', str(args.torch_threads))
    configure_cpu(args.torch_threads)
    folders = [output_dir(args, seed) for seed in seeds]
    for folder in folders:   # all checked before any is written
        check_output_dir(args, folder)
    population = len(seeds) > 1
    runs = [SeedRun(args, seed, folder, f'seed {seed}: ' if population else '')
            for seed, folder in zip(seeds, folders)]
    try:
        tensorboard = TensorBoardLog(args.tensorboard) if args.tensorboard else None
    except RuntimeError as error:
        raise SystemExit(f'train: {error}')
    stop = StopRequest()
    try:
        # a population flies its seeds' episodes in turn: each seed sees only its own env,
        # agent and generators, so the order changes nothing but the interleaving in time
        while not all(run.finished for run in runs):
            for run in (run for run in runs if not run.finished):
                if stop.requested:
                    for unfinished in (run for run in runs if not run.finished):
                        unfinished.save()
                    print(f'train: stopped after episode {", ".join(str(r.done) for r in runs)}'
                          '; continue with the same command and --resume', file=sys.stderr)
                    return 130
                run.fly_episode(tensorboard)
        for run in runs:
            run.finish()
    finally:
        stop.restore()
        for run in runs:
            run.close()
        if tensorboard is not None:
            tensorboard.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
