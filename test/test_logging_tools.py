# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The operator's and researcher's views: landing lines, TensorBoard rows, the run plot."""

import csv
from pathlib import Path

from conftest import load_script
import numpy as np
import pytest
from ua2mdc_ros.logs.landing_log import decision_values, LandingLog
from ua2mdc_ros.logs.training_log import DecisionMeans, OutcomeWindow

ROOT = Path(__file__).resolve().parents[1]


def test_landing_line_means_the_decisions_of_its_episode_only():
    log = LandingLog()
    log.on_uncertainty({'cvar_mean': 100.0, 'epistemic_std': 9.0, 'aleatoric_spread': 9.0})
    log.on_episode({'event': 'start', 'episode': 1})
    for cvar, epistemic in ((10.0, 1.0), (20.0, 3.0)):
        log.on_uncertainty({'cvar_mean': cvar, 'epistemic_std': epistemic,
                            'aleatoric_spread': 0.5})
    line = log.on_episode({'event': 'end', 'episode': 1, 'outcome': 'landed', 'return': 250.0,
                           'steps': 300, 'success': True, 'wind_power': 5.0,
                           'turbulence_power': 0.5})
    assert line == ('landing 1: LANDED (success), return 250.0, 300 steps, wind 5.0, '
                    'turbulence 0.50 | mean CVaR 15.0, epistemic 2.00, aleatoric 0.50')


def test_landing_log_takes_end_events_without_optional_fields():
    log = LandingLog()
    line = log.on_episode({'event': 'end', 'outcome': 'crashed', 'return': None})
    assert line.startswith('landing 1: CRASHED, return -, - steps |')
    assert 'wind' not in line
    assert log.summary_line().startswith('summary of 1 landings: 0 successes, 0 landed, '
                                         '1 crashed')


def test_outcome_window_counts_the_last_episodes_only():
    window = OutcomeWindow(size=4)
    for outcome, success in [('crashed', False)] * 3 + [('landed', True)] * 3:
        window.add(outcome, success)
    assert window.rates() == {'success_rate_100': 0.75, 'crash_rate_100': 0.25}


def test_trainer_episode_scalars_from_decisions_and_event():
    now = [10.0]
    means = DecisionMeans(lambda: now[0])
    for cvar in (1.0, 2.0, 6.0):
        means.add({'cvar_mean': cvar, 'epistemic_std': cvar / 10})
    now[0] = 12.0
    row = means.end_episode({'event': 'end', 'return': -50.0, 'steps': 300},
                            {'losses/critic': 0.5, 'losses/actor': -3.0},
                            {'success_rate_100': 0.0, 'crash_rate_100': 1.0})
    assert row['cvar_mean'] == pytest.approx(3.0)
    assert row['epistemic_std'] == pytest.approx(0.3)
    assert row['steps_per_s'] == pytest.approx(150.0)
    assert row['critic_loss'] == 0.5 and row['return'] == -50.0
    assert means.count == 0 and means.started == 12.0   # the next episode starts afresh


def test_plot_run_rolling_mean_and_png(tmp_path):
    pytest.importorskip('matplotlib')
    plot_run = load_script('plot_run')
    values = np.arange(1.0, 8.0)
    expected = [np.mean(values[max(0, i - 2):i + 1]) for i in range(7)]
    assert plot_run.rolling_mean(values, window=3) == pytest.approx(expected)
    fields = ('episode', 'return', 'outcome', 'success', 'epistemic_std')
    with (tmp_path / 'episodes.csv').open('w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for i in range(1, 31):
            writer.writerow({'episode': i, 'return': i * 10 - 200, 'success': int(i > 20),
                             'outcome': 'crashed' if i < 10 else 'landed',
                             'epistemic_std': 1.0 / i})
    assert plot_run.main([str(tmp_path)]) == 0
    assert (tmp_path / 'curves.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert plot_run.main([str(tmp_path / 'missing')]) == 2


def test_the_landing_log_says_how_long_before_the_end_the_crash_alarm_came():
    log = LandingLog()
    quiet = {'cvar_mean': 1.0, 'epistemic_std': 0.1, 'aleatoric_spread': 0.2}
    log.on_episode({'event': 'start'}, 0.0)
    log.on_uncertainty({**quiet, 'alarm': 0.0}, 9.0)
    log.on_uncertainty({**quiet, 'alarm': 1.0}, 10.0)
    log.on_uncertainty({**quiet, 'alarm': 0.0}, 10.5)
    log.on_uncertainty({**quiet, 'alarm': 1.0}, 11.0)    # the first alarm counts, not this one
    line = log.on_episode({'event': 'end', 'outcome': 'crashed', 'return': -100, 'steps': 60},
                          11.5)
    assert line.endswith('| CRASH ALARM 1.5 s before the end')
    log.on_episode({'event': 'start'}, 12.0)
    log.on_uncertainty({**quiet, 'alarm': 0.0}, 12.5)
    assert log.on_episode({'event': 'end', 'outcome': 'landed', 'return': 200, 'steps': 30},
                          13.0).endswith('| no crash alarm')
    assert log.summary_line().endswith(
        'crash alarm before 1 of 1 crashes and in 0 of 1 other landings')
    plain = LandingLog()   # a policy without a calibration: not a word about alarms
    plain.on_uncertainty(quiet, 1.0)
    assert 'alarm' not in plain.on_episode({'event': 'end', 'outcome': 'landed', 'return': 1,
                                            'steps': 1}, 2.0)
    assert 'alarm' not in plain.summary_line()
    segments = {k: np.array([v]) for k, v in quiet.items()}
    assert decision_values(segments) == quiet
    assert decision_values({**segments, 'alarm': np.array([1.0])})['alarm'] == 1.0
