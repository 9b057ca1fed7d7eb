# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""scripts/run_experiments.py: the plan the results issue asks for, and what each run owes."""

from pathlib import Path

from conftest import load_script
import pytest


@pytest.fixture
def runner(tmp_path, monkeypatch):
    """Load the runner script with its runs folder, and no choice yet, in tmp_path."""
    script = load_script('run_experiments')
    monkeypatch.setattr(script, 'RUNS', tmp_path)
    monkeypatch.setattr(script, 'SELECTION', tmp_path / 'selection.json')
    return script


def test_the_plan_holds_every_run_of_the_results():
    names = [name for name, _ in load_script('run_experiments').plan()]
    expected = ([f'{a}_seed{s}' for s in range(5) for a in ('ua2mdc', 'td3', 'ddpg')]
                + [f'sb3_td3_seed{s}' for s in range(3)]
                + [f'ua2mdc_alpha{a}_seed{s}' for a in ('0.1', '0.5', '1.0') for s in (0, 1)]
                + [f'ua2mdc_risk_seed{s}' for s in range(5)]
                + [f'{a}_val_seed{s}' for a in ('ua2mdc_alpha0.1', 'td3') for s in range(5)]
                + [f'sb3_td3_val_seed{s}' for s in range(3)]
                + [f'ua2mdc_alpha0.1_bf16_val_seed{s}' for s in (3, 4)])   # issue 47's parity
    assert sorted(names) == sorted(expected) and len(names) == len(set(names))


def test_every_run_trains_in_fp32_but_the_bf16_parity_runs_which_wait_for_native_bf16(
        runner, monkeypatch):
    """Pin fp32 (auto would tie a run's numbers to the CPU); the bf16 parity runs wait."""
    import policies.cpu
    for name, args in runner.plan():
        if name.startswith('sb3'):
            continue
        owed = [step for step in runner.steps(name, args) if step[0] == 'ua2mdc_ros.tools.train']
        if runner.state(name, args) in ('to do', 'in progress'):
            train_args = [str(a) for a in owed[0][1]]
            precision = train_args[train_args.index('--precision') + 1]
            assert precision == ('bf16' if '_bf16_' in name else 'fp32'), name
    parity = [args for name, args in runner.plan() if '_bf16_' in name]
    monkeypatch.setattr(policies.cpu, 'cpu_flags', lambda: {'avx2'})
    assert all(runner.waits_for_bf16(args) for args in parity)
    monkeypatch.setattr(policies.cpu, 'cpu_flags', lambda: {'avx512_bf16'})
    assert not any(runner.waits_for_bf16(args) for args in parity)


def test_a_validated_run_trains_until_safe_then_scores_best_pt_on_the_selection_set(
        runner, tmp_path):
    args = ['--algorithm', 'td3', '--seed', '3']
    owed = list(runner.steps('td3_val_seed3', args))
    assert [m for m, _, _ in owed] == ['ua2mdc_ros.tools.train', 'ua2mdc_ros.tools.evaluate']
    train_args, evaluate_args = owed[0][1], owed[1][1]
    assert '--until-safe' in train_args and '--validate-every' in train_args
    assert train_args[train_args.index('--episodes') + 1] == runner.VALIDATED_BUDGET
    assert str(evaluate_args[0]).endswith('td3_val_seed3/best.pt')
    assert evaluate_args[evaluate_args.index('--seed') + 1] == 8500   # never 5000 or 9000


def test_the_validated_peer_trains_until_safe_with_the_same_budget(runner):
    owed = list(runner.steps('sb3_td3_val_seed1', ['--seed', '1']))
    assert len(owed) == 1 and owed[0][0].endswith('sb3_peer.py')
    args = owed[0][1]
    assert '--until-safe' in args and args[args.index('--validate-every') + 1] == 50
    assert args[args.index('--episodes') + 1] == runner.VALIDATED_BUDGET
    assert runner.state('sb3_td3_val_seed1', ['--seed', '1']) == 'to do'


def test_test_episodes_are_owed_only_after_the_choice(runner, tmp_path, monkeypatch):
    """Before selection.json: best.pt on the selection set only; after: both on the test set."""
    monkeypatch.setattr(runner, 'RUNS', tmp_path)
    monkeypatch.setattr(runner, 'SELECTION', tmp_path / 'selection.json')
    folder, peer = tmp_path / 'td3_val_seed2', tmp_path / 'sb3_td3_val_seed2'
    folder.mkdir()
    peer.mkdir()
    for name in ('final.pt', 'best.pt', 'evaluation_selection.json'):
        (folder / name).write_text('{}')
    (peer / 'evaluation_selection.json').write_text('{}')
    args = ['--algorithm', 'td3', '--seed', '2']
    assert runner.state('td3_val_seed2', args) == 'done' and not list(runner.steps(
        'td3_val_seed2', args))
    assert runner.state('sb3_td3_val_seed2', ['--seed', '2']) == 'done'
    (tmp_path / 'selection.json').write_text('{}')
    owed = list(runner.steps('td3_val_seed2', args))
    assert [(Path(a[0]).name, a[a.index('--seed') + 1]) for _, a, _ in owed] == \
        [('best.pt', 9000), ('final.pt', 9000)]
    outputs = [Path(a[a.index('--output') + 1]).name for _, a, _ in owed]
    assert outputs == ['evaluation_test.json', 'evaluation_test_final.json']
    assert all(a[a.index('--episode-rows') + 1] == 'outcomes' for _, a, _ in owed)
    (peer_owed,) = runner.steps('sb3_td3_val_seed2', ['--seed', '2'])
    assert peer_owed[0].endswith('sb3_peer.py') and '--test' in peer_owed[1]


def test_a_run_owes_only_what_is_missing(runner, tmp_path):
    args = ['--algorithm', 'ua2mdc', '--seed', '0']
    folder = tmp_path / 'ua2mdc_seed0'
    folder.mkdir()
    assert runner.state('ua2mdc_seed0', args) == 'to do'
    assert [m for m, _, _ in runner.steps('ua2mdc_seed0', args)][0] == 'ua2mdc_ros.tools.train'
    (folder / 'resume.pt').write_bytes(b'')
    first = next(runner.steps('ua2mdc_seed0', args))
    assert runner.state('ua2mdc_seed0', args) == 'in progress' and '--resume' in first[1]
    for name in ('final.pt', 'evaluation.json', 'evaluation_actor.json'):
        (folder / name).write_bytes(b'')
    # trained and evaluated before the shield existed: calibrate, then evaluate with it
    assert runner.state('ua2mdc_seed0', args) == 'trained'
    owed = list(runner.steps('ua2mdc_seed0', args))
    assert [m for m, _, _ in owed] == ['ua2mdc_ros.tools.evaluate',
                                       'ua2mdc_ros.tools.calibrate_shield',
                                       'ua2mdc_ros.tools.evaluate']
    assert '--heavy-episodes' in owed[0][1] and '--shield' in owed[2][1]
    (folder / 'evaluation_heavy.json').write_bytes(b'')
    (folder / 'evaluation_shield.json').write_bytes(b'')
    assert runner.state('ua2mdc_seed0', args) == 'done'
    assert list(runner.steps('ua2mdc_seed0', args)) == []


def test_a_risk_conditioned_run_owes_each_risk_level_and_the_shield(runner, tmp_path):
    args = dict(runner.plan())['ua2mdc_risk_seed0']
    assert '--risk-conditioned' in args
    (tmp_path / 'ua2mdc_risk_seed0').mkdir()
    (tmp_path / 'ua2mdc_risk_seed0' / 'final.pt').write_bytes(b'')
    owed = [(module, args) for module, args, _ in runner.steps('ua2mdc_risk_seed0', args)]
    levels = [a[a.index('--alpha') + 1] for m, a in owed if '--alpha' in a]
    assert levels == ['0.05', '0.1', '0.5', '1.0']
    assert [m for m, _ in owed].count('ua2mdc_ros.tools.calibrate_shield') == 1
    assert owed[-1][1][-1].name == 'evaluation.json'
    assert any('--shield' in a for _, a in owed) and any('--heavy-episodes' in a for _, a in owed)


def test_the_risk_conditioned_agents_run_after_their_seeds_and_before_the_alpha_sweep():
    names = [name for name, _ in load_script('run_experiments').plan()]
    assert names.index('ua2mdc_risk_seed1') < names.index('ua2mdc_seed2')
    assert names.index('ua2mdc_seed4') < names.index('ua2mdc_risk_seed2')
    assert names.index('ua2mdc_risk_seed4') < names.index('ua2mdc_alpha0.1_seed0')


def test_a_parked_run_waits_in_the_cache_folder_and_resumes_exactly(
        runner, tmp_path, monkeypatch):
    """Parking keeps training state out of the repository: in $XDG_CACHE_HOME, checked."""
    import csv
    import lzma
    from ua2mdc_ros.tools import train
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'cache'))
    small = ['--algorithm', 'td3', '--buffer-size', '5000', '--hidden-sizes', '16',
             '--batch-size', '16', '--learning-starts', '32', '--validate-every', '0']
    train.main([*small, '--episodes', '4', '--output-dir', str(tmp_path / 'whole')])
    folder = tmp_path / 'td3_seed0'
    train.main([*small, '--episodes', '2', '--output-dir', str(folder)])
    written = runner.park(folder)
    place = tmp_path / 'cache' / 'ua2mdc_ros' / 'parked' / 'td3_seed0'
    assert [p.parent for p in written] == [place, place]
    assert b'next_obs_rows' in lzma.decompress(written[0].read_bytes())   # each obs once
    assert not [p for p in folder.iterdir() if p.name.startswith('resume.') and
                p.name not in ('resume.pt', 'resume.prev.pt')]   # nothing new in the run
    # what a fresh clone of a stopped run has on this machine: no resume.pt, no final.pt
    for name in ('resume.pt', 'resume.prev.pt', 'final.pt'):
        (folder / name).unlink(missing_ok=True)
    args = ['--algorithm', 'td3', '--seed', '0']
    assert runner.state('td3_seed0', args) == 'in progress'
    assert runner.unpark(folder) and not runner.unpark(folder)   # its own is never overwritten
    train.main([*small, '--episodes', '4', '--output-dir', str(folder), '--resume'])

    def rows(out):
        return [(r['return'], r['steps'], r['critic_loss'])
                for r in csv.DictReader((out / 'episodes.csv').open())]
    assert rows(folder) == rows(tmp_path / 'whole')
    (folder / 'resume.pt').unlink()
    (place / 'resume.parked').write_bytes(b'x' * 4000)   # corrupted while it waited
    with pytest.raises(SystemExit, match='does not match its digest'):
        runner.unpark(folder)
    assert not (folder / 'resume.pt').exists()
    runner.remove_parked(folder)
    assert not place.exists()
    assert runner.state('td3_seed0', args) != 'in progress'   # a new machine: it starts again


def test_an_unfinished_run_resumes_before_a_new_one_starts(runner, tmp_path, monkeypatch):
    unfinished = tmp_path / 'ua2mdc_alpha0.1_seed0'
    unfinished.mkdir()
    (unfinished / 'resume.pt').write_bytes(b'')
    started = []

    class Finished:
        def poll(self):
            return 0

    def start(module, args, log):
        started.append((log.parent.name, module, '--resume' in args))
        return Finished()
    monkeypatch.setattr(runner, 'python_module', start)
    monkeypatch.setattr(runner.time, 'sleep', lambda seconds: None)
    monkeypatch.setattr(runner.signal, 'signal', lambda *args: None)
    # the new run comes first in the plan, the unfinished one goes first all the same
    assert runner.main(['--jobs', '1', '--only', 'ua2mdc_risk_seed2',
                        'ua2mdc_alpha0.1_seed0']) == 0
    firsts = [(name, resumed) for name, module, resumed in started
              if module == 'ua2mdc_ros.tools.train']
    assert firsts == [('ua2mdc_alpha0.1_seed0', True), ('ua2mdc_risk_seed2', False)]
