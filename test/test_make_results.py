# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Scripts/make_results.py: intervals against published values, pooling over seeds."""

import csv
import json
from pathlib import Path

from conftest import load_script
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
make_results = load_script('make_results')   # puts scripts/ on the path for its report/
from report import common, safety, shipped, stats, validated  # noqa: E402,I100
from report.crowd import crowd_section  # noqa: E402,I100


@pytest.mark.parametrize('count, n, low, high', [
    # Newcombe (1998), Statistics in Medicine 17:857-872, Table I, method 3 (Wilson score)
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718)])
def test_wilson_interval_matches_newcombe_1998(count, n, low, high):
    interval = stats.wilson_interval(count, n)
    assert interval == pytest.approx((low, high), abs=5e-5)


def write_run(folder: Path, episodes: int, crashes_variable: int, crashes_extreme: int,
              rewards: float, crashed_at=None):
    """Write a run folder; training episode i (from 0) crashed if crashed_at(i), else every 4th."""
    folder.mkdir(parents=True)
    with (folder / 'episodes.csv').open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['episode', 'return', 'steps', 'outcome', 'success', 'total_steps',
                         'epistemic_std'])
        for i in range(episodes):
            crashed = crashed_at(i) if crashed_at else i % 4 == 0
            writer.writerow([i + 1, 0.0, 10, 'crashed' if crashed else 'landed',
                             int(not crashed), 10 * (i + 1), 2.0 if i < 500 else 1.0])
    (folder / 'config.json').write_text(json.dumps({'episodes': 1000}))

    def scenario(crashes):
        return {'episodes': 500, 'rewards': rewards, 'rewards_std': 1.0, 'steps': 300.0,
                'crashes': crashes, 'successes': 400, 'landed': 450, 'timed_out': 0}
    (folder / 'evaluation.json').write_text(json.dumps(
        {'variable': scenario(crashes_variable), 'extreme': scenario(crashes_extreme)}))


def test_rates_pool_every_episode_of_every_finished_seed(tmp_path):
    runs = tmp_path / 'runs'
    write_run(runs / 'td3_seed0', 1000, 10, 50, rewards=200.0)
    write_run(runs / 'td3_seed1', 1000, 30, 70, rewards=100.0)
    write_run(runs / 'td3_seed2', 400, 0, 0, rewards=999.0)       # unfinished: not counted
    assert make_results.main(['--results', str(tmp_path)]) == 0
    text = (tmp_path / 'README.md').read_text()
    td3 = [line for line in text.splitlines() if line.startswith('| TD3 | 2 (1,000')]
    # variable: 40 crashes of 1,000 episodes; rewards 150 +- 70.7 (std over the two seeds)
    assert '4.0 % [3.0, 5.4]' in td3[0] and '150 +- 71' in td3[0]
    assert '12.0 % [10.1, 14.2]' in td3[1]                      # extreme: 120 of 1,000
    # training: 250 crashes per finished seed (every 4th episode), the unfinished one in
    # progress
    assert '| TD3 | 2 | 250 +- 0 |' in text and 'seed 2 (episode 400)' in text
    assert (tmp_path / 'learning_curves.png').exists()
    assert (tmp_path / 'alpha_sweep.png').exists()


def test_the_alpha_sweep_lists_each_seed_under_the_pooled_row(tmp_path):
    runs = tmp_path / 'runs'
    write_run(runs / 'ua2mdc_alpha0.1_seed0', 1000, 3, 7, rewards=200.0)
    write_run(runs / 'ua2mdc_alpha0.1_seed1', 1000, 5, 9, rewards=200.0,
              crashed_at=lambda i: i < 100)
    assert make_results.main(['--results', str(tmp_path)]) == 0
    text = (tmp_path / 'README.md').read_text()
    # pooled: 8 / 1,000 variable (Wilson [0.4, 1.6] %), 16 / 1,000 extreme ([1.0, 2.6] %)
    assert '| 0.1 | 2 | 0.8 % [0.4, 1.6] | 80.0 % ' in text and '| 1.6 % [1.0, 2.6] |' in text
    # per seed: evaluation crashes, and training crashes (every 4th episode: 250; the first 100)
    assert '| 0.1 | 0 | 3 / 7 | 250 |' in text and '| 0.1 | 1 | 5 / 9 | 100 |' in text


def test_the_landing_gif_shows_the_first_extreme_evaluation_episode(tmp_path):
    from PIL import Image
    gif = load_script('make_landing_gif')
    frames, terms, _ = gif.fly(ROOT / 'models' / 'ua2mdc_lander.pt', max_steps=6)
    again = gif.fly(ROOT / 'models' / 'ua2mdc_lander.pt', max_steps=6)[1]
    assert terms == again                  # the same seeded episode every time
    assert len(terms) == 6 and len(frames) == 3 and all(s > 0 for _, s in terms)
    assert gif.make_gif(ROOT / 'models' / 'ua2mdc_lander.pt', tmp_path / 'a.gif', 6) == 3
    image = Image.open(tmp_path / 'a.gif')
    assert image.n_frames == 3 and image.size == ((600 + gif.PANEL_WIDTH) // 2, 200)


def add_evaluation(folder: Path, name: str, crashes: dict, shield_fraction: float = 0.0):
    """Write one more evaluation file of a run: {scenario: crashes of 500}."""
    def scenario(count):
        return {'episodes': 500, 'rewards': 100.0, 'rewards_std': 1.0, 'steps': 300.0,
                'crashes': count, 'successes': 400, 'landed': 450, 'timed_out': 0,
                'shield_fraction': shield_fraction}
    (folder / name).write_text(json.dumps({s: scenario(c) for s, c in crashes.items()}))


def test_the_dial_and_the_shield_are_tabulated_over_seeds(tmp_path):
    runs = tmp_path / 'runs'
    for seed in (0, 1):
        folder = runs / f'ua2mdc_risk_seed{seed}'
        write_run(folder, 1000, 6, 6, rewards=100.0)               # evaluation.json: 0.25
        # seed 0 crashes less at every lower alpha; seed 1 breaks it at 0.05
        for alpha, crashes in (('0.05', 2 if seed == 0 else 9), ('0.1', 4), ('0.5', 8),
                               ('1.0', 10)):
            add_evaluation(folder, f'evaluation_alpha{alpha}.json',
                           {'variable': crashes, 'extreme': crashes})
        add_evaluation(folder, 'evaluation_heavy.json', {'heavy': 30})
        add_evaluation(folder, 'evaluation_shield.json',
                       {'variable': 1, 'extreme': 3, 'heavy': 20}, shield_fraction=0.1)
        shielded = runs / f'ua2mdc_seed{seed}'
        write_run(shielded, 1000, 10, 40, rewards=100.0)
        add_evaluation(shielded, 'evaluation_heavy.json', {'heavy': 100})
        add_evaluation(shielded, 'evaluation_shield.json',
                       {'variable': 2, 'extreme': 10, 'heavy': 50}, shield_fraction=0.05)
    assert make_results.main(['--results', str(tmp_path)]) == 0
    text = (tmp_path / 'README.md').read_text()
    assert ('no more crashes (both scenarios, at every step of the dial): 1 of 2 evaluated '
            'seeds (where not: seed 1, variable, alpha 0.1 -> 0.05: 4 -> 9 crashes; seed 1, '
            'extreme, alpha 0.1 -> 0.05: 4 -> 9 crashes). Pooled over 2 seeds: more crashes '
            'at variable, alpha 0.1 -> 0.05 (8 -> 11 crashes); extreme, alpha 0.1 -> 0.05 '
            '(8 -> 11 crashes).') in text
    # 0.05: (2 + 9) of 1,000 crashes pooled over the two risk-conditioned seeds
    assert '| 0.05 | risk-conditioned | 2 | 1.1 % [0.6, 2.0]' in text
    heavy = [line for line in text.splitlines() if line.startswith('| heavy |')]
    # heavy: 2 x 100 of 1,000 crashes with the shield off, 2 x 50 with it on; the
    # risk-conditioned agents 2 x 30 and 2 x 20
    assert heavy[0].startswith('| heavy | alpha 0.25 | off | 2 | 20.0 % [17.6, 22.6]')
    assert heavy[1].startswith('| heavy | alpha 0.25 | on | 2 | 10.0 % [8.3, 12.0]')
    assert '5.0%' in heavy[1]
    assert heavy[2].startswith('| heavy | risk-conditioned | off | 2 | 6.0 % [4.7, 7.6]')
    assert heavy[3].startswith('| heavy | risk-conditioned | on | 2 | 4.0 % [3.0, 5.4]')
    assert '10.0%' in heavy[3]
    extreme_on = [line for line in text.splitlines()
                  if line.startswith('| extreme | alpha 0.25 | on |')]
    # 2 x 10 of 1,000 crashes (goal <= 1 %), 80 % successes (goal >= 86 %)
    assert extreme_on[0].endswith(
        '| missed: crashes 1.0 points above 1.0%, successes 6.0 points below 86% |')
    assert (tmp_path / 'safety.png').exists()


@pytest.mark.parametrize('avoided, added, p', [
    # exact binomial, two-sided, p = 1/2 (by hand: 2 x sum_{k <= min} C(n, k) / 2^n)
    (0, 6, 2 / 64), (6, 0, 2 / 64), (1, 5, 14 / 64), (3, 3, 1.0), (0, 0, 1.0),
    (2, 10, 2 * (1 + 12 + 66) / 4096)])
def test_the_sign_test_is_the_exact_binomial_one(avoided, added, p):
    assert stats.sign_test(avoided, added) == pytest.approx(p)


def flown(outcomes, evaluation_seed, shield_fraction=0.0):
    """Return an evaluation of extreme wind only, with one 10-step episode per outcome."""
    episodes = [{'outcome': o, 'success': o == 'landed', 'steps': 10,
                 'shield_fraction': shield_fraction} for o in outcomes]
    return {'evaluation_seeds': {'extreme': evaluation_seed}, 'episodes': {'extreme': episodes},
            'extreme': {'episodes': len(outcomes), 'rewards': 0.0, 'steps': 10.0,
                        'crashes': outcomes.count('crashed'),
                        'successes': outcomes.count('landed'),
                        'shield_fraction': shield_fraction}}


def test_the_shield_is_read_episode_by_episode_against_the_same_episodes_unshielded():
    off = ['crashed', 'crashed', 'crashed', 'landed', 'landed', 'timed_out']
    on = ['landed', 'crashed', 'timed_out', 'crashed', 'landed', 'timed_out']

    def run(off_seed, on_seed):
        return {'finished': True, 'evaluations': {
            'evaluation.json': flown(off, off_seed),
            'evaluation_shield.json': flown(on, on_seed, shield_fraction=0.5)}}
    # seed 2 flew its shielded episodes on another evaluation seed: nothing to pair
    runs = {'ua2mdc_seed0': run(5001, 5001), 'ua2mdc_seed1': run(5001, 5001),
            'ua2mdc_seed2': run(5001, 9999)}
    assert [seed for seed, _, _ in safety.shield_pairs(runs, 'ua2mdc', 'extreme')] == [0, 1]
    # episodes 1 and 3 avoid a crash, episode 4 adds one
    rows = [r for r in safety.shield_per_seed(runs) if r.startswith('| alpha 0.25 |')]
    assert rows == [f'| alpha 0.25 | {seed} | extreme | 3 -> 2 of 6 | 2 -> 2 | 50.0% | '
                    '2 / 1 (p = 1) |' for seed in (0, 1)]
    found = common.evaluated(runs, 'ua2mdc', 'evaluation_shield.json')
    pooled = safety.shield_row('extreme', 'alpha 0.25', 'on', found,
                               safety.shield_pairs(runs, 'ua2mdc', 'extreme'))
    assert '| 4 / 2 (p = 0.69), 2 seeds |' in pooled


@pytest.mark.parametrize('crash_rate, success_rate, verdict', [
    (0.005, 0.95, 'met'), (0.0, 1.0, 'met'),
    (0.076, 0.79, 'missed: crashes 7.1 points above 0.5%, successes 16.0 points below 95%'),
    (0.02, 0.99, 'missed: crashes 1.5 points above 0.5%')])
def test_the_goal_verdict_says_by_how_much_it_is_missed(crash_rate, success_rate, verdict):
    assert common.goal_verdict(crash_rate, success_rate, 0.005, 0.95) == verdict


def test_crash_auroc_counts_pairs_and_half_ties():
    spread = np.array([3.0, 4.0, 1.0, 2.0, 3.0])
    crashed = np.array([True, True, False, False, False])
    # crashed {3, 4} against others {1, 2, 3}: 5 pairs above, 1 tie, of 6 -> 5.5 / 6
    assert stats.crash_auroc(spread, crashed) == pytest.approx(5.5 / 6)
    assert stats.crash_auroc(spread, np.zeros(5, dtype=bool)) is None


def test_each_seed_says_when_it_learned_to_land(tmp_path):
    runs = tmp_path / 'runs'
    # seed 0 crashes in episodes 1-300, then never: the window of the 100 episodes ending at
    # episode e (300 <= e <= 400) holds 400 - e crashes, >= 20 up to e = 380, so from episode
    # 381 on the running rate stays below 20 %
    write_run(runs / 'ua2mdc_seed0', 1000, 10, 50, rewards=200.0, crashed_at=lambda i: i < 300)
    write_run(runs / 'ua2mdc_seed1', 1000, 10, 50, rewards=200.0,
              crashed_at=lambda i: i % 2 == 0)                        # never learns
    assert make_results.main(['--results', str(tmp_path)]) == 0
    text = (tmp_path / 'README.md').read_text()
    # spread 2.0 in episodes 1-500 and 1.0 after (write_run)
    assert '| alpha 0.25 | 0 | 381 | 300 | 0 | 2.00 | 1.00 | 10 / 50 |' in text
    assert '| alpha 0.25 | 1 | - | 500 | 50 | 2.00 | 1.00 | 10 / 50 |' in text
    assert "Spearman's rank correlation" not in text     # two runs are too few to rank
    assert (tmp_path / 'seed_traces.png').exists()


def test_spearman_ranks_ties_at_their_mean_rank():
    # no ties: 1 - 6 * sum(d^2) / (n (n^2 - 1)) = 1 - 6 * 4 / 120
    assert stats.spearman([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(0.8)
    # x's tie takes ranks 2.5, 2.5: Pearson of [1, 2.5, 2.5, 4] and [1, 3, 2, 4] = 4.5 / sqrt(22.5)
    assert list(stats.average_ranks([1, 2, 2, 3])) == [1, 2.5, 2.5, 4]
    assert stats.spearman([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(4.5 / 22.5 ** 0.5)
    assert stats.spearman([1, 1, 1], [1, 2, 3]) is None


def test_seeds_are_ranked_by_what_training_says_of_evaluation(tmp_path):
    runs = tmp_path / 'runs'
    # crashes in training rise with the seed (every 4th, 3rd, 2nd episode and every one of the
    # last 100), and so do evaluation crashes: a rank correlation of 1
    for seed, every in enumerate((4, 3, 2, 1)):
        write_run(runs / f'ua2mdc_seed{seed}', 1000, seed, 10 * seed, rewards=200.0,
                  crashed_at=lambda i, every=every: i % every == 0)
    assert make_results.main(['--results', str(tmp_path)]) == 0
    text = (tmp_path / 'README.md').read_text()
    assert ("Across the 4 evaluated runs above, Spearman's rank correlation with evaluation "
            'crashes (both scenarios summed): crashes in training 1.00, crashes in episodes '
            '901-1000 1.00, '
            'epistemic spread in episodes 701-1000 -.') in text     # the same in every run


def write_validated(folder: Path, episodes: int, validations, trained: bool, tests=None):
    """Write a validated run: episodes.csv (every 5th episode crashed), validation.csv, tests."""
    folder.mkdir(parents=True)
    (folder / 'config.json').write_text('{}')
    with (folder / 'episodes.csv').open('w', newline='') as f:
        writer = csv.DictWriter(f, ['episode', 'outcome', 'success'])
        writer.writeheader()
        writer.writerows({'episode': i + 1, 'outcome': 'crashed' if i % 5 == 0 else 'landed',
                          'success': int(i % 5 != 0)} for i in range(episodes))
    with (folder / 'validation.csv').open('w', newline='') as f:
        writer = csv.DictWriter(f, ['episode', 'variable_crashes', 'extreme_crashes',
                                    'episodes_per_scenario', 'safe', 'best'])
        writer.writeheader()
        writer.writerows({'episode': e, 'variable_crashes': v, 'extreme_crashes': x,
                          'episodes_per_scenario': 25, 'safe': int(v + x == 0), 'best': b}
                         for e, v, x, b in validations)
    if trained:
        (folder / 'final.pt').write_text('')
    for name, (variable, extreme) in (tests or {}).items():
        (folder / name).write_text(json.dumps({
            scenario: {'episodes': 500, 'crashes': c, 'successes': s, 'rewards': 200.0,
                       'steps': 300.0}
            for scenario, (c, s) in (('variable', variable), ('extreme', extreme))}))


def test_validated_runs_say_why_they_stopped_and_pool_their_test_episodes(tmp_path):
    runs = tmp_path / 'runs'
    write_run(runs / 'td3_seed0', 1000, 10, 50, rewards=200.0)
    safe_stop = [(50, 3, 5, 1), (100, 0, 0, 1), (150, 0, 0, 0)]
    write_validated(runs / 'td3_val_seed0', 150, safe_stop, True, {
        'evaluation_test.json': ((3, 480), (6, 470)),
        'evaluation_test_final.json': ((9, 450), (12, 440))})
    write_validated(runs / 'td3_val_seed1', 1000, [(950, 0, 0, 1), (1000, 1, 0, 0)], True, {
        'evaluation_test.json': ((7, 490), (14, 460))})
    write_validated(runs / 'td3_val_seed2', 120, [(50, 9, 9, 1), (100, 4, 8, 1)], False)
    lines = validated.validated_section(runs, tmp_path / 'validation.png')
    text = '\n'.join(lines)
    # 150 episodes, every 5th crashed: 30; best.pt is the last validation marked best
    assert '| TD3 | 0 | 150 | safe twice in a row | 30 | episode 100: 0 crashes of 50 | - |' \
        in text
    assert '| TD3 | 1 | 1000 | budget | 200 | episode 950: 0 crashes of 50 |' in text
    assert '| TD3 | 2 | 120 | training | 24 | episode 100: 12 crashes of 50 |' in text
    assert '| TD3 | 3 | not started |' in text
    # best.pt over seeds 0-1: variable crashes 3 + 7 of 1000 (seed range 0.6-1.4 %)
    best = next(line for line in lines if line.startswith('| TD3 | best | 2 |'))
    low, high = stats.wilson_interval(10, 1000)
    assert f'1.0 % [{100 * low:.1f}, {100 * high:.1f}] (0.6-1.4)' in best
    assert '(92.0-94.0)' in best.split(' | ')[6]          # extreme successes 470 and 460
    assert [line for line in lines if line.startswith('| TD3 | final | 1 |')]
    assert (tmp_path / 'validation.png').exists()


def test_the_best_validation_is_set_beside_the_last_ones_and_the_selection_score(tmp_path):
    runs = tmp_path / 'runs'
    # crashes of 50 per validation: 20, 5, 1 (kept as best), 6: the mean rate is 32 / 200
    write_validated(runs / 'td3_val_seed0', 200,
                    [(50, 10, 10, 1), (100, 2, 3, 0), (150, 0, 1, 1), (200, 4, 2, 0)], True,
                    {'evaluation_selection.json': ((8, 180), (12, 170))})
    write_validated(runs / 'td3_val_seed1', 100, [(50, 1, 1, 1)], False)   # no selection yet
    lines = validated.validated_section(runs, tmp_path / 'validation.png')
    rows = [line for line in lines if line.startswith('| TD3 | ') and line.count('%') >= 3]
    low, high = stats.wilson_interval(20, 1000)     # 500 + 500 selection episodes
    assert rows == [f'| TD3 | 0 | 150 | 2.0 % | 16.0 % | 2.0 % [{100 * low:.1f}, '
                    f'{100 * high:.1f}] | not flown |']
    assert not [line for line in lines if 'rank correlation of the selection' in line]


def test_selection_scores_are_set_beside_the_test_scores_and_ranked_against_them(tmp_path):
    runs = tmp_path / 'runs'
    # selection crashes 20, 40, 60 of 1000; test crashes 30, 10, 50: ranks 1 2 3 against
    # 2 1 3, so Spearman's rho = 1 - 6 * (1 + 1 + 0) / (3 * (9 - 1)) = 0.5
    for seed, selected, tested in ((0, 20, 30), (1, 40, 10), (2, 60, 50)):
        write_validated(runs / f'td3_val_seed{seed}', 100, [(100, 0, 0, 1)], True,
                        {'evaluation_selection.json': ((selected, 450), (0, 450)),
                         'evaluation_test.json': ((0, 450), (tested, 450))})
    # a run scored on the selection episodes only is in the table, not in the correlation
    write_validated(runs / 'td3_val_seed3', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_selection.json': ((5, 450), (0, 450))})
    lines = validated.validated_section(runs, tmp_path / 'validation.png')
    assert any(line.startswith('| TD3 | 3 | 100 |') and line.endswith('| not flown |')
               for line in lines)
    low, high = stats.wilson_interval(10, 1000)
    assert any(line.startswith('| TD3 | 1 | 100 |') and
               line.endswith(f'| 1.0 % [{100 * low:.1f}, {100 * high:.1f}] |') for line in lines)
    assert "Spearman's rank correlation of the selection and test crash rates over the 3 " \
        'runs flown on both: 0.50.' in lines


def test_each_method_s_chosen_policy_is_held_to_the_goal_and_the_recipe_compared(tmp_path):
    runs = tmp_path / 'runs'
    # UA2-MDC seeds 0-1 and TD3 seed 0 flew the test episodes: (crashes, successes) per scenario
    write_validated(runs / 'ua2mdc_alpha0.1_val_seed0', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_test.json': ((2, 480), (4, 460))})
    write_validated(runs / 'ua2mdc_alpha0.1_val_seed1', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_test.json': ((9, 400), (30, 350))})
    write_validated(runs / 'td3_val_seed0', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_test.json': ((10, 450), (60, 400))})
    (tmp_path / 'selection.json').write_text(json.dumps({
        'ua2mdc': {'chosen': {'seed': 0, 'run': 'ua2mdc_alpha0.1_val_seed0'}},
        'td3': {'chosen': {'seed': 0, 'run': 'td3_val_seed0'}}, 'sb3_td3': {'chosen': None}}))
    lines = validated.validated_section(runs, tmp_path / 'validation.png')
    chosen = next(line for line in lines if line.startswith('| UA2-MDC (alpha = 0.1) | seed 0'))
    # 2 of 500 = 0.4 % meets <= 0.5 %; 480 of 500 = 96 %; extreme 4 = 0.8 %, but 92 % >= 90 %
    assert chosen.endswith('| variable met; extreme met |')
    td3 = next(line for line in lines if line.startswith('| TD3 | seed 0'))
    # 10 of 500 = 2.0 %: 1.5 points above 0.5 %; 450 = 90 %: 5 points below 95 %
    assert 'variable missed: crashes 1.5 points above 0.5%, successes 5.0 points below 95%' in td3
    assert 'extreme missed: crashes 11.0 points above 1.0%' in td3
    assert not any(line.startswith('| SB3') and 'seed' in line for line in lines)
    # pooled extreme: UA2-MDC 34 of 1000, TD3 60 of 500; apart only if the intervals are
    ours, theirs = stats.wilson_interval(34, 1000), stats.wilson_interval(60, 500)
    assert ours[1] < theirs[0]
    recipe = next(line for line in lines if line.startswith('Extreme-wind test crashes'))
    assert 'over 2 seeds; TD3 12.0 %' in recipe and '(below, intervals apart)' in recipe
    # seed by seed: UA2-MDC seed 1 misses by 1.3 points (9 of 500) and 15 points (400 of 500)
    seed1 = next(line for line in lines if line.startswith('| UA2-MDC (alpha = 0.1) | 1 | best'))
    assert 'variable missed: crashes 1.3 points above 0.5%, successes 15.0 points below 95%' \
        in seed1
    assert not any(' | final | ' in line for line in lines)      # no final.pt was flown


def test_the_shipped_line_names_the_chosen_run_and_its_test_episodes(tmp_path):
    training = tmp_path / 'shipped_training'
    training.mkdir()
    assert 'not yet committed' in shipped.shipped_line(tmp_path)
    (training / 'source.json').write_text(json.dumps({'run': 'ua2mdc_alpha0.1_val_seed3'}))
    (training / 'evaluation_test.json').write_text(json.dumps({
        scenario: {'episodes': 500, 'crashes': c, 'successes': 475, 'rewards': 0, 'steps': 0}
        for scenario, c in (('variable', 0), ('extreme', 5))}))
    line = shipped.shipped_line(tmp_path)
    assert line.startswith('The shipped policy is `ua2mdc_alpha0.1_val_seed3` (best.pt)')
    low, high = stats.wilson_interval(5, 500)
    assert (f'extreme wind: crashes 1.0 % [{100 * low:.1f}, {100 * high:.1f}], successes '
            '95.0 %') in line
    assert 'variable wind: crashes 0.0 % [0.0, 0.8]' in line


def with_outcomes(crashed_variable, crashed_extreme, episodes=20) -> dict:
    """Return a test evaluation with outcome rows: the listed episodes crashed, others landed."""
    result = {'episodes': {}}
    for scenario, crashed in (('variable', crashed_variable), ('extreme', crashed_extreme)):
        result[scenario] = {'episodes': episodes, 'crashes': len(crashed), 'successes': 0,
                            'rewards': 0.0, 'steps': 0.0}
        result['episodes'][scenario] = [
            {'outcome': 'crashed' if i in crashed else 'landed', 'success': False}
            for i in range(episodes)]
    return result


def test_best_and_final_and_the_chosen_policies_are_paired_episode_by_episode(tmp_path):
    runs = tmp_path / 'runs'
    tests = {0: {'evaluation_test_final.json': with_outcomes([0, 1, 2], [0, 1, 2, 3, 4, 5]),
                 'evaluation_test.json': with_outcomes([2, 3], [])},
             1: {'evaluation_test_final.json': with_outcomes([10], []),
                 'evaluation_test.json': with_outcomes([10], [])}}
    for seed, files in tests.items():
        write_validated(runs / f'td3_val_seed{seed}', 100, [(100, 0, 0, 1)], True)
        for name, result in files.items():
            (runs / f'td3_val_seed{seed}' / name).write_text(json.dumps(result))
    write_validated(runs / 'ua2mdc_alpha0.1_val_seed0', 100, [(100, 0, 0, 1)], True)
    (runs / 'ua2mdc_alpha0.1_val_seed0' / 'evaluation_test.json').write_text(
        json.dumps(with_outcomes([0], [1, 2])))
    (tmp_path / 'selection.json').write_text(json.dumps({
        'ua2mdc': {'chosen': {'seed': 0, 'run': 'ua2mdc_alpha0.1_val_seed0'}},
        'td3': {'chosen': {'seed': 0, 'run': 'td3_val_seed0'}}}))
    lines = validated.validated_section(runs, tmp_path / 'validation.png')
    # pooled over seeds 0-1: final crashed in episodes 0 and 1 that best.pt landed, best in 3
    assert '| TD3: final.pt -> best.pt | 2 | 4 -> 3 | 2 / 1 (p = 1) | 6 -> 0 | 6 / 0 ' \
        '(p = 0.031) |' in lines
    # ours (UA2-MDC, chosen) crashed in variable episode 0, TD3's choice in 2 and 3
    assert '| chosen: TD3 -> UA2-MDC (alpha = 0.1) | 1 | 2 -> 1 | 2 / 1 (p = 1) | 0 -> 2 | ' \
        '0 / 2 (p = 0.5) |' in lines
    assert not any(line.startswith('| UA2-MDC (alpha = 0.1): final.pt') for line in lines)


def test_no_validated_run_no_section(tmp_path):
    (tmp_path / 'runs').mkdir()
    assert validated.validated_section(tmp_path / 'runs', tmp_path / 'v.png') == []


def test_the_readme_results_lead_with_the_test_episodes_then_the_first_round(tmp_path):
    runs = tmp_path / 'runs'
    write_run(runs / 'td3_seed0', 1000, 10, 50, rewards=200.0)
    write_validated(runs / 'td3_val_seed0', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_test.json': ((3, 480), (6, 470))})
    write_validated(runs / 'td3_val_seed1', 100, [(100, 0, 0, 1)], True,
                    {'evaluation_test.json': ((7, 490), (14, 460))})
    text = shipped.seeds_line(common.load_runs(runs), runs)
    tested, first = text.split('\n\n')
    low, high = stats.wilson_interval(20, 1000)     # extreme: 6 + 14 of 500 + 500
    assert tested.startswith('Validated while training')
    assert 'TD3, 2 seeds: crashes 1.0 % [' in tested
    assert f'/ 2.0 % [{100 * low:.1f}, {100 * high:.1f}] (extreme)' in tested
    assert first.startswith('The first round') and 'TD3, 1 seed: crashes 2.0 % [' in first
    # before any test flight, only the first round
    assert shipped.seeds_line(common.load_runs(runs), tmp_path / 'none') \
        .startswith('The first round')


def crowd_flight(job, crashed, episodes=20, scenarios=('variable', 'extreme', 'heavy')):
    """Return a crowd search flight: the listed episodes crashed in each scenario."""
    result = {'job': job, 'episodes': {}}
    for scenario in scenarios:
        rows = [{'outcome': 'crashed' if i in crashed else 'landed', 'success': i not in crashed,
                 'mean_member_spread': 0.1 + 0.01 * i * (scenario == 'heavy'),
                 'mean_epistemic_std': 1.0, 'member_fraction': 0.5} for i in range(episodes)]
        result['episodes'][scenario] = rows
        result[scenario] = {'episodes': episodes, 'crashes': len(crashed),
                            'successes': episodes - len(crashed), 'timed_out': 0,
                            'rewards': 0.0, 'steps': 0.0}
    return result


def test_the_crowd_tables_pair_the_crowd_with_the_single_policy(tmp_path):
    crowd = {'members': ['results/runs/a/best.pt', 'results/runs/b/best.pt'],
             'judges': ['results/runs/a/best.pt'],
             'rule': {'name': 'judged', 'alpha': 0.1, 'ucb_lambda': 0.0, 'gate': 0.0,
                      'margin': 0.0}}
    folder = tmp_path / 'crowd'
    (folder / 'test').mkdir(parents=True)
    (folder / 'selection').mkdir()
    (folder / 'choice.json').write_text(json.dumps({
        'member_sets': {'both': crowd['members']}, 'kept_set': 'both',
        'judges': {'cvar': crowd['judges'], 'min_q': ['results/runs/c/best.pt']},
        'chosen': 'judged_cvar', 'chosen_job': crowd}))
    (folder / 'selection' / 'judged_cvar.json').write_text(json.dumps(
        crowd_flight(crowd, {1}, scenarios=('variable', 'extreme'))))
    # the single policy crashes in episodes 0-5, the crowd in 5 only: 5 avoided, none added
    (folder / 'test' / 'single.json').write_text(json.dumps(
        crowd_flight({'single': 'models/x.pt'}, set(range(6)))))
    (folder / 'test' / 'chosen.json').write_text(json.dumps(crowd_flight(crowd, {5})))
    text = '\n'.join(crowd_section(tmp_path))
    pooled = stats.sign_test(15, 0)       # 5 avoided in each of three scenarios
    assert f'| 15 / 0 (p = {pooled:.2g}) |' in text
    assert '| judged_cvar | both | judged by UA2-MDC judges (CVaR)' in text
    assert '**chosen**' in text
    line = ' '.join(shipped.crowd_shipped_text(tmp_path))
    assert 'crowd (`models/ua2mdc_crowd.pt`) of 2 validated policies (a, b)' in line
    assert "the single policy crashed 18 times to the crowd's 3" in line
    # member spread grows with the episode in heavy flights (0.10-0.29), stays 0.10 in extreme
    # wind: 19 of 20 heavy flights above every extreme one, the first tied with all 20
    expected = (19 * 20 + 0.5 * 20) / 400
    assert f'| {expected:.2f} | - | 50.0 % / 50.0 % / 50.0 % |' in text


def test_a_validation_the_ros_run_lacks_is_named_with_the_stop_that_cut_it_short():
    """Gaps only between the ROS run's own rows; each with the stop within 50 episodes after."""
    from report.ros_validated import validation_gaps

    def rows(*episodes):
        return [{'episode': str(e)} for e in episodes]
    local = {'validations': rows(50, 100, 150, 200, 250, 300, 350)}
    ros = {'validations': rows(50, 150, 250), 'stops': [40, 201, 260]}
    assert validation_gaps(ros, local) == [
        (100, 'no stop of the run explains it'),
        (200, 'the run was stopped after 201 training episodes')]
    assert validation_gaps({'validations': [], 'stops': []}, local) == []
    done = {'validations': rows(50, 100, 150, 200, 250, 300), 'stops': [], 'episodes': 350,
            'done': True}
    assert validation_gaps(done, local) == [
        (350, 'asked after the last training episode; the vehicle of this run stopped first '
              '(one now awaits the word)')]


def test_bf16_parity_sets_each_bf16_seed_beside_its_fp32_run_and_its_interval(tmp_path):
    from report.bf16_parity import bf16_parity_section

    def run(name, crashes, minutes=None):
        folder = tmp_path / 'runs' / name
        folder.mkdir(parents=True)
        (folder / 'validation.csv').write_text(
            'episode,variable_crashes,extreme_crashes,variable_successes,extreme_successes,best'
            '\n50,3,4,10,9,1\n100,0,1,20,19,1\n')
        (folder / 'train.log').write_text(
            'episode 10/1000\n' + (f'train: done, 500000 steps in {minutes} min (40 steps/s '
                                   'overall); final checkpoint x\n' if minutes else ''))
        if crashes is not None:
            (folder / 'evaluation_test.json').write_text(json.dumps(
                {s: {'episodes': 500, 'crashes': c} for s, c in zip(('variable', 'extreme'),
                                                                    crashes)}))
    assert bf16_parity_section(tmp_path) == []         # no bf16 run begun: no section
    run('ua2mdc_alpha0.1_val_seed3', (2, 6), 196.6)
    run('ua2mdc_alpha0.1_bf16_val_seed3', (3, 20), 101.2)
    run('ua2mdc_alpha0.1_val_seed4', (7, 14), 180.0)
    run('ua2mdc_alpha0.1_bf16_val_seed4', None)        # still training
    rows = [line for line in bf16_parity_section(tmp_path) if line.startswith('| 3 |') or
            line.startswith('| 4 |')]
    # fp32 seed 3: 2/500 -> Wilson [0.11 %, 1.45 %], 6/500 -> [0.55 %, 2.59 %]: 3/500 (0.6 %)
    # inside, 20/500 (4.0 %) not
    assert rows[0] == ('| 3 | fp32 | 0 | 2 | 1 (episode 100) | 197 (42) | 0.4 % [0.1, 1.4] '
                       '(2/500) | 1.2 % [0.6, 2.6] (6/500) | - |')
    assert rows[1].startswith('| 3 | bf16 | 0 | 2 | 1 (episode 100) | 101 (82) | 0.6 % [0.2, 1.7] '
                              '(3/500) | 4.0 % [2.6, 6.1] (20/500) |')
    assert rows[1].endswith('| variable: yes, extreme: no |')
    assert rows[3] == '| 4 | bf16 (training) | 0 | 2 | 1 (episode 100) | - | - | - | - |'
    assert (tmp_path / 'bf16_parity.png').exists()


def test_each_ros_run_sits_beside_the_in_process_run_of_its_precision(tmp_path):
    """seed3 (fp32) and seed3_bf16 through ROS, each beside the in-process run it is set to."""
    from report.ros_validated import ros_validated_section

    def run(folder, best_episode, crashes, log=None):
        folder.mkdir(parents=True)
        (folder / 'validation.csv').write_text(
            'episode,variable_crashes,extreme_crashes,variable_successes,extreme_successes,best'
            f'\n{best_episode},1,2,20,19,1\n')
        (folder / 'evaluation_test.json').write_text(json.dumps(
            {s: {'crashes': crashes, 'episodes': 500} for s in ('variable', 'extreme')}))
        if log is not None:
            (folder / 'setup.log').write_text(log)
    landings = ''.join(f'[INFO] [1.0] [lander_seed3.monitor]: landing {i}: LANDED\n'
                       for i in range(1, 4))
    run(tmp_path / 'ros_validated' / 'seed3', 50, 1, landings + '# seed 3: done\n')
    run(tmp_path / 'ros_validated' / 'seed3_bf16', 100, 2, landings)
    run(tmp_path / 'runs' / 'ua2mdc_alpha0.1_val_seed3', 150, 3)
    run(tmp_path / 'runs' / 'ua2mdc_alpha0.1_bf16_val_seed3', 200, 4)
    rows = [line for line in ros_validated_section(tmp_path) if line.startswith('| 3 ')]
    # Wilson 95 % of 1, 2, 3 and 4 crashes in 500 episodes
    assert rows == [
        '| 3 | through ROS | 3 | 1 | 3 (episode 50) | 0.2 % [0.0, 1.1] (1/500) | '
        '0.2 % [0.0, 1.1] (1/500) |',
        '| 3 | in-process | 0 | 1 | 3 (episode 150) | 0.6 % [0.2, 1.7] (3/500) | '
        '0.6 % [0.2, 1.7] (3/500) |',
        '| 3 | through ROS, bf16 (training) | 3 | 1 | 3 (episode 100) | 0.4 % [0.1, 1.4] '
        '(2/500) | 0.4 % [0.1, 1.4] (2/500) |',
        '| 3 | in-process, bf16 | 0 | 1 | 3 (episode 200) | 0.8 % [0.3, 2.0] (4/500) | '
        '0.8 % [0.3, 2.0] (4/500) |']
