# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Run the experiments of results/ (training, then evaluation), a few at a time, resumably.

    python scripts/run_experiments.py                 # everything not yet done, 2 at a time
    python scripts/run_experiments.py --list          # what is done, in progress, to do
    python scripts/run_experiments.py --only ua2mdc_seed3 td3_seed3

Each run lives in results/runs/<name>/: train.log (raw progress), episodes.csv, config.json,
final.pt, evaluate.log, evaluation.json (the deployment rule) and, for UA2-MDC,
evaluation_actor.json (the noise-free actor alone, one candidate). A run with a resume.pt is
continued from it (`train --resume`), never patched; a run with final.pt is only evaluated.
The public peer, Stable-Baselines3 TD3 on seeds 0-2 (scripts/sb3_peer.py), trains and evaluates
in one go, and resumes as the others do.
Stop with Ctrl-C or SIGTERM: each training run finishes its episode, saves resume.pt and stops.
Pause for a benchmark with `pkill -STOP -f ua2mdc_ros.tools.train` and go on with `-CONT`.

Training state never enters git, in any form or size. A run should finish on the machine
where it started; one that cannot finish in this session is parked with `--park` (stop the
runner first): its resume state is written compactly (the replay memory keeps each observation
once, not obs and next_obs; xz-compressed) with its digest under the user's cache folder
(`$XDG_CACHE_HOME/ua2mdc_ros/parked/<run>/`, default `~/.cache`), and the runner rebuilds
resume.pt from there before it resumes the run (unfinished runs go before new ones), removing
it once the run is trained. On a new machine the cache is gone: the run starts again (say so in
the notes).

Every run uses 1 torch thread (two runs share the 2 cores) and the defaults of Table II.
"""

import argparse
from dataclasses import dataclass
import hashlib
import io
import lzma
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Tuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from policies.buffer import compact_state, expand_state  # noqa: E402
from policies.files.checkpoint import (atomic_write_bytes, read_resume_state,  # noqa: E402
                                       write_resume_state)
from policies.registry import algorithm_spec  # noqa: E402
from sim_bridge.episode_seeds import (SELECTION_EPISODES, SELECTION_SEED,  # noqa: E402
                                      TEST_EPISODES, TEST_SEED)
import torch  # noqa: E402
RUNS = ROOT / 'results' / 'runs'
# written by scripts/select_policy.py --write once every validated run is scored: the choice
SELECTION = ROOT / 'results' / 'selection.json'
EPISODES = 1000
CHECKPOINT_EVERY = 25
SB3_SEEDS = 3
SB3_PEER = ROOT / 'scripts' / 'sb3_peer.py'
SEEDS = tuple(range(5))
ALPHA_SWEEP = ('0.1', '0.5', '1.0')   # fixed-alpha UA2-MDC runs beside the paper's 0.25
ALPHA_SEEDS = (0, 1)
# a risk-conditioned agent is evaluated at each of these (evaluation.json: the trained 0.25)
RISK_LEVELS = ('0.05', '0.1', '0.5', '1.0')
HEAVY_EPISODES = 500   # the harder condition of the shield's evaluation (windy_lander 'heavy')
# validated runs (train --until-safe): validation every 50 episodes on 25 + 25 episodes, stop
# once safe twice in a row, else after the budget; best.pt is then scored on the selection set.
# The budget is what a run of UA2-MDC can finish on the slowest CPU we get (about 28 steps/s
# with two runs at once) in two sessions, parked once: 1000 episodes are about 340k-480k steps.
VALIDATED_BUDGET = 1000
VALIDATED_TRAINING = ['--validate-every', 50, '--validation-episodes', 50, '--until-safe']
PARKED = 'resume.parked'         # a parked resume.pt, compact, in the user's cache folder
PARKED_DIGEST = 'resume.parked.sha256'


def parked_dir() -> Path:
    """Where parked runs wait: the user's cache folder, never the repository."""
    cache = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(cache) / 'ua2mdc_ros' / 'parked'


def plan():
    """
    (name, train arguments) in the order they run.

    Our three algorithms of a seed together, so a partial set is still a like-for-like
    comparison, with the Stable-Baselines3 peer for seeds 0-2. The risk-conditioned agents (the
    run-time risk dial) of ALPHA_SEEDS come right after those seeds' own runs, so the safety
    features are measured while the other seeds train; the remaining risk-conditioned agents
    come next (the safety features are judged on all five seeds), the alpha sweep last. A
    risk-conditioned agent is evaluated at each of RISK_LEVELS too.
    """
    def ours(seed):
        return [(f'{algorithm}_seed{seed}', ['--algorithm', algorithm, '--seed', str(seed)])
                for algorithm in ('ua2mdc', 'td3', 'ddpg')]

    def peer(seed):
        return [(f'sb3_td3_seed{seed}', ['--seed', str(seed)])] if seed < SB3_SEEDS else []

    def risk_conditioned(seed):
        return [(f'ua2mdc_risk_seed{seed}',
                 ['--algorithm', 'ua2mdc', '--seed', str(seed), '--risk-conditioned'])]

    later_seeds = [seed for seed in SEEDS if seed not in ALPHA_SEEDS]
    runs = [run for seed in ALPHA_SEEDS for run in ours(seed)]
    runs += [run for seed in ALPHA_SEEDS for run in risk_conditioned(seed) + peer(seed)]
    runs += [run for seed in later_seeds for run in ours(seed) + peer(seed)]
    runs += [run for seed in later_seeds for run in risk_conditioned(seed)]
    for alpha in ALPHA_SWEEP:
        for seed in ALPHA_SEEDS:
            runs.append((f'ua2mdc_alpha{alpha}_seed{seed}',
                         ['--algorithm', 'ua2mdc', '--seed', str(seed), '--cvar-alpha', alpha]))
    return runs + validated_plan() + bf16_parity_plan()


@dataclass(frozen=True)
class ValidatedMethod:
    """A method of the validated comparison: its runs, their seeds and what validation keeps."""

    label: str               # in the results' tables
    prefix: str              # its runs are <prefix>_seed<N>
    seeds: Tuple[int, ...]
    train_args: Tuple[str, ...]   # of train (or of the peer's script); {seed} is the seed
    best: str = 'best.pt'    # the checkpoint its validation kept: the candidate chosen among

    def run_name(self, seed: int) -> str:
        return f'{self.prefix}_seed{seed}'

    def arguments(self, seed: int) -> list:
        return [argument.format(seed=seed) for argument in self.train_args]


# the validated runs, each trained by `train --until-safe` (the peer: its own EvalCallback);
# scripts/select_policy.py chooses among each method's seeds, make_results reports them
VALIDATED_METHODS = {
    'ua2mdc': ValidatedMethod(
        'UA2-MDC (alpha = 0.1)', 'ua2mdc_alpha0.1_val', SEEDS,
        ('--algorithm', 'ua2mdc', '--seed', '{seed}', '--cvar-alpha', '0.1')),
    'td3': ValidatedMethod('TD3', 'td3_val', SEEDS, ('--algorithm', 'td3', '--seed', '{seed}')),
    'sb3_td3': ValidatedMethod('SB3 TD3 (peer, EvalCallback)', 'sb3_td3_val',
                               tuple(range(SB3_SEEDS)), ('--seed', '{seed}'), best='best.zip'),
}


# issue 47's learning parity: the crowd's UA2-MDC members (alpha 0.1, seeds 3 and 4) trained
# again with bf16 updates and the same validation, flown on the same selection and test
# episodes. Run only where the CPU has native bf16: emulated, bf16 is many times slower than
# fp32 (bench/RESULTS.md, section 2b). Every other run trains in fp32, the committed runs' own.
BF16_PARITY = ValidatedMethod(
    'UA2-MDC (alpha = 0.1), bf16 updates', 'ua2mdc_alpha0.1_bf16_val', (3, 4),
    ('--algorithm', 'ua2mdc', '--seed', '{seed}', '--cvar-alpha', '0.1', '--precision', 'bf16'))


def bf16_parity_plan():
    return [(BF16_PARITY.run_name(seed), BF16_PARITY.arguments(seed))
            for seed in BF16_PARITY.seeds]


def waits_for_bf16(train_args) -> bool:
    """Whether a run needs a CPU with native bf16 that this machine lacks."""
    from policies.cpu import resolve_precision
    return '--precision' in train_args and \
        train_args[train_args.index('--precision') + 1] == 'bf16' and \
        resolve_precision('auto')[0] != 'bf16'


def validated_plan():
    """
    Return the validated runs (names end in _val_seed<N>), seed by seed.

    Every method's run of a seed together, so a partial set is still like for like.
    """
    return [(method.run_name(seed), method.arguments(seed)) for seed in SEEDS
            for method in VALIDATED_METHODS.values() if seed in method.seeds]


def is_validated(name: str) -> bool:
    return '_val_seed' in name


def risk_evaluation(alpha: str) -> str:
    """Return the evaluation file of a risk-conditioned agent flown at alpha."""
    return 'evaluation.json' if alpha == '0.25' else f'evaluation_alpha{alpha}.json'


def evaluations(name: str, train_args) -> list:
    """
    Return (output file, checkpoint, evaluate arguments) owed by a trained run.

    evaluation.json comes last; the checkpoint is the run folder's file evaluated.
    """
    if is_validated(name):   # best.pt on the selection set; test episodes come after choosing
        return [('evaluation_selection.json', 'best.pt',
                 ['--seed', SELECTION_SEED, '--episodes', SELECTION_EPISODES,
                  '--extreme-episodes', SELECTION_EPISODES]), *test_evaluations()]
    owed = []
    if algorithm_spec(train_args[train_args.index('--algorithm') + 1]).risk_aware:
        owed.append(('evaluation_actor.json', ['--num-candidates', 1]))
    if '--risk-conditioned' in train_args:
        owed += [(risk_evaluation(alpha), ['--alpha', alpha]) for alpha in RISK_LEVELS]
    if name.startswith(('ua2mdc_seed', 'ua2mdc_risk')):   # the shield (calibrated first), off, on
        heavy = ['--heavy-episodes', HEAVY_EPISODES]
        owed.append(('evaluation_heavy.json', ['--episodes', 0, '--extreme-episodes', 0, *heavy]))
        owed.append(('evaluation_shield.json', ['--shield', *heavy]))
    return [(output, 'final.pt', arguments)
            for output, arguments in owed + [('evaluation.json', [])]]


def test_evaluations(best: str = 'best.pt', final: str = 'final.pt') -> list:
    """
    Return a validated run's test evaluations: none until every choice is made.

    Once SELECTION exists, best and final each fly the test episodes once (TEST_SEED).
    """
    if not SELECTION.exists():
        return []
    test = ['--seed', TEST_SEED, '--episodes', TEST_EPISODES, '--extreme-episodes', TEST_EPISODES,
            '--episode-rows', 'outcomes']   # the tables pair best and final episode by episode
    return [('evaluation_test.json', best, test), ('evaluation_test_final.json', final, test)]


def state(name: str, train_args=None) -> str:
    folder = RUNS / name
    if name.startswith('sb3_td3') and is_validated(name):
        outputs = ['evaluation_selection.json', *(o for o, _, _ in test_evaluations())]
    elif train_args is None or name.startswith('sb3_td3'):   # the peer's one evaluation
        outputs = ['evaluation.json']
    else:
        outputs = [output for output, _, _ in evaluations(name, train_args)]
    if all((folder / output).exists() for output in outputs):
        return 'done'
    if (folder / 'final.pt').exists():
        return 'trained'
    if (folder / 'resume.pt').exists() or is_parked(folder):
        return 'in progress'
    return 'to do'


def parked_form(state: dict) -> bytes:
    """Return a resume state, its replay memory compacted, serialised and xz-compressed."""
    training = {**state['training'], 'buffer': compact_state(state['training']['buffer'])}
    buffer = io.BytesIO()
    torch.save({**state, 'training': training}, buffer)
    return lzma.compress(buffer.getvalue(), preset=6)


def unparked_form(data: bytes) -> dict:
    """Undo parked_form: the resume state it was made from."""
    state = torch.load(io.BytesIO(lzma.decompress(data)), weights_only=True)
    state['training']['buffer'] = expand_state(state['training']['buffer'])
    return state


def same_state(a, b) -> bool:
    """Two resume states hold the same values, tensor for tensor (bit for bit)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and \
            all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(same_state, a, b))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and \
            torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8))
    return a == b


def park(folder: Path, cache: Path = None) -> list:
    """
    Park folder/resume.pt compactly in the user's cache folder; return the files written.

    The parked form is checked to rebuild the very same state before anything is written.
    """
    place = (cache or parked_dir()) / folder.name
    state = read_resume_state(folder / 'resume.pt')
    data = parked_form(state)
    if not same_state(unparked_form(data), state):
        raise SystemExit(f'run_experiments: {folder.name}: the parked form does not rebuild '
                         'its resume state; nothing parked')
    place.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(place / PARKED, data)
    atomic_write_bytes(place / PARKED_DIGEST, hashlib.sha256(data).hexdigest().encode())
    return [place / PARKED, place / PARKED_DIGEST]


def is_parked(folder: Path, cache: Path = None) -> bool:
    return ((cache or parked_dir()) / folder.name / PARKED).exists()


def unpark(folder: Path, cache: Path = None) -> bool:
    """
    Rebuild a parked resume.pt, unless the folder has its own; True if it did.

    The parked form must match the digest taken when it was parked (SystemExit otherwise, left
    as it is).
    """
    place = (cache or parked_dir()) / folder.name
    if not (place / PARKED).exists() or (folder / 'resume.pt').exists():
        return False
    data = (place / PARKED).read_bytes()
    digest = (place / PARKED_DIGEST).read_text().strip() if (place / PARKED_DIGEST).exists() \
        else ''
    if hashlib.sha256(data).hexdigest() != digest:
        raise SystemExit(f'run_experiments: {folder.name}: its parked state in {place} does '
                         'not match its digest; not resuming from it')
    write_resume_state(folder / 'resume.pt', unparked_form(data))   # atomic: never half a file
    return True


def remove_parked(folder: Path, cache: Path = None) -> None:
    """Remove a run's parked state from the cache folder."""
    place = (cache or parked_dir()) / folder.name
    for name in (PARKED, PARKED_DIGEST):
        (place / name).unlink(missing_ok=True)
    if place.is_dir() and not any(place.iterdir()):
        place.rmdir()


def python_module(module: str, args, log: Path) -> subprocess.Popen:
    """`python -m module args` (or, for a path, `python path args`), its output on `log`."""
    env = {**os.environ, 'OMP_NUM_THREADS': '1', 'PYTHONUNBUFFERED': '1'}
    handle = log.open('a')
    target = ['-m', module] if not module.endswith('.py') else [module]
    handle.write(f'# {time.strftime("%Y-%m-%d %H:%M:%S")} python {" ".join(target)} '
                 f'{" ".join(map(str, args))}\n')
    handle.flush()
    return subprocess.Popen([sys.executable, *target, *map(str, args)], cwd=ROOT, env=env,
                            stdout=handle, stderr=subprocess.STDOUT)


def steps(name: str, train_args):
    """Return the commands still owed by one run, in order."""
    folder = RUNS / name
    current = state(name, train_args)
    budget = [*VALIDATED_TRAINING, '--episodes', VALIDATED_BUDGET] if is_validated(name) else \
        ['--episodes', EPISODES]
    if name.startswith('sb3_td3'):   # trains and evaluates in one go, then the test episodes
        if current != 'done' and (folder / 'evaluation_selection.json').exists():
            yield str(SB3_PEER), ['--test', '--output-dir', folder], folder / 'evaluate_test.log'
        elif current != 'done':
            resume = ['--resume'] if current == 'in progress' else []
            yield str(SB3_PEER), [*train_args, *budget, '--output-dir', folder, *resume], \
                folder / 'train.log'
        return
    if current in ('to do', 'in progress'):
        resume = ['--resume'] if current == 'in progress' else []
        # fp32 unless the run says: auto would make a run's numbers depend on the CPU
        precision = [] if '--precision' in train_args else ['--precision', 'fp32']
        yield 'ua2mdc_ros.tools.train', [*train_args, *budget, *precision, '--torch-threads',
                                         1, '--checkpoint-every', CHECKPOINT_EVERY,
                                         '--output-dir', folder, *resume], folder / 'train.log'
    for output, checkpoint_name, arguments in evaluations(name, train_args):
        if (folder / output).exists():
            continue
        log = folder / output.replace('evaluation', 'evaluate').replace('.json', '.log')
        checkpoint = folder / checkpoint_name
        if '--shield' in arguments:
            yield 'ua2mdc_ros.tools.calibrate_shield', [checkpoint], folder / 'shield.log'
        yield 'ua2mdc_ros.tools.evaluate', [checkpoint, *arguments, '--output',
                                            folder / output], log


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--jobs', type=int, default=2, help='runs at once')
    parser.add_argument('--only', nargs='+', default=None, help='run names')
    parser.add_argument('--list', action='store_true')
    parser.add_argument('--park', action='store_true',
                        help="keep each unfinished run's resume state in the user's cache "
                             'folder for a later session (stop the runner first)')
    args = parser.parse_args(argv)
    runs = [(n, a) for n, a in plan() if args.only is None or n in args.only]
    if args.list:
        for name, train_args in runs:
            waits = ' (waits for a CPU with native bf16)' if waits_for_bf16(train_args) else ''
            print(f'{state(name, train_args):<12} {name}{waits}')
        return 0
    if args.park:
        for name, train_args in runs:
            if (RUNS / name / 'resume.pt').exists() and state(name, train_args) == 'in progress':
                written = park(RUNS / name)
                print(f'run_experiments: parked {name} in {written[0].parent} (never '
                      'committed); commit its config.json, episodes.csv, validation.csv and '
                      'train.log')
        return 0
    for name, train_args in runs:
        if state(name, train_args) == 'in progress':
            if unpark(RUNS / name):
                print(f'run_experiments: {name}: rebuilt resume.pt from its parked form',
                      flush=True)
        else:
            remove_parked(RUNS / name)   # trained: its parked state is of no more use
    # unfinished runs first, in plan order: fewer runs are left to park at the end of a session
    owing = [(name, train_args) for name, train_args in runs if state(name, train_args) != 'done'
             and not waits_for_bf16(train_args)]
    owing.sort(key=lambda run: state(*run) != 'in progress')
    queue = [(name, list(steps(name, train_args))) for name, train_args in owing]
    running = {}  # name -> (process, remaining steps)
    stopping = False

    def stop(signum, frame):
        nonlocal stopping
        stopping = True
        for process, _ in running.values():
            process.send_signal(signal.SIGTERM)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)

    while queue or running:
        while queue and len(running) < args.jobs and not stopping:
            name, owed = queue.pop(0)
            (RUNS / name).mkdir(parents=True, exist_ok=True)
            module, module_args, log = owed[0]
            print(f'run_experiments: {name}: {module}', flush=True)
            running[name] = (python_module(module, module_args, log), owed[1:])
        time.sleep(5)
        for name, (process, owed) in list(running.items()):
            code = process.poll()
            if code is None:
                continue
            del running[name]
            if code != 0:
                print(f'run_experiments: {name} stopped with exit code {code}', flush=True)
                continue
            if owed and not stopping:
                module, module_args, log = owed[0]
                print(f'run_experiments: {name}: {module}', flush=True)
                running[name] = (python_module(module, module_args, log), owed[1:])
            elif not owed:
                print(f'run_experiments: {name} done', flush=True)
        if stopping and not running:
            break
    return 0


if __name__ == '__main__':
    sys.exit(main())
