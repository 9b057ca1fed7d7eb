# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The crash alarm (policies/safety/alarm.py) against hand computations and known models."""

import json
import math

from conftest import load_script
import numpy as np
from policies import make_agent
from policies.config import UA2MDCConfig
from policies.safety.alarm import (AlarmCalibration, calibration_from_metadata, CALIBRATION_KEY,
                                   crash_labels, crash_risk, CrashAlarm, FEATURES, fit_alarm,
                                   fit_logistic, flight_features)
import pytest


def calibration(**changes) -> AlarmCalibration:
    values = {'weights': (1.0, 0.5, -0.2, 0.3, 0.1), 'bias': -2.0,
              'feature_mean': (0.0,) * 5, 'feature_scale': (1.0,) * 5,
              'window': 3, 'horizon_s': 2.0, 'step_hz': 50.0, 'threshold': 0.3,
              'false_alarm_rate': 0.01, 'fitted_on': 'hand-made'}
    return AlarmCalibration(**{**values, **changes})


def test_features_are_the_logs_and_the_running_max_by_hand():
    terms = np.array([[0.5, 0.1, 2.0], [0.4, 0.3, 1.0], [0.3, 0.2, 1.0], [0.2, 0.05, 1.0]])
    features = flight_features(terms, window=2)
    assert features.shape == (4, len(FEATURES))
    assert features[:, 0] == pytest.approx(np.log([0.1, 0.3, 0.2, 0.05]))
    # max over the last 2 decisions of this flight: 0.1, max(0.1, 0.3), max(0.3, 0.2), ...
    assert features[:, 1] == pytest.approx(np.log([0.1, 0.3, 0.3, 0.2]))
    assert features[:, 2] == pytest.approx([0.5, 0.4, 0.3, 0.2])
    # how far the CVaR fell from its best of the last 2 decisions: 0, 0.5 - 0.4, 0.4 - 0.3, ...
    assert features[:, 3] == pytest.approx([0.0, 0.1, 0.1, 0.1])
    assert features[:, 4] == pytest.approx(np.log([2.0, 1.0, 1.0, 1.0]))


def test_the_live_alarm_gives_the_offline_risk_and_forgets_at_reset():
    rng = np.random.default_rng(0)
    terms = np.column_stack([rng.normal(size=40), rng.uniform(0, 1, 40), rng.uniform(0, 2, 40)])
    terms[7, 1] = 0.0   # a spread of exactly zero stays finite
    cal = calibration()
    offline = crash_risk(cal, flight_features(terms, cal.window))
    alarm = CrashAlarm(cal)
    for flight in range(2):   # the second flight must not see the first one's history
        alarm.reset()
        live = [alarm.update(*row) for row in terms]
        assert [risk for risk, _ in live] == pytest.approx(offline.tolist(), rel=1e-12)
        assert [on for _, on in live] == (offline >= cal.threshold).tolist()
    risk = 1.0 / (1.0 + math.exp(-(np.dot(cal.weights, flight_features(terms, 3)[0]) - 2.0)))
    assert offline[0] == pytest.approx(risk)
    assert alarm.update(float('nan'), 0.1, 0.1)[1] is False


def test_crash_labels_mark_the_horizon_before_a_crash_only():
    assert crash_labels(5, True, 2).tolist() == [False, False, False, True, True]
    assert crash_labels(2, True, 10).tolist() == [True, True]
    assert not crash_labels(5, False, 2).any()


def test_logistic_fit_recovers_a_known_model_and_is_a_stationary_point():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40000, 2))
    true_w, true_b = np.array([1.5, -0.7]), -1.0
    y = (rng.uniform(size=40000) < 1 / (1 + np.exp(-(x @ true_w + true_b)))).astype(float)
    w, b = fit_logistic(x, y, l2=0.0)
    assert w == pytest.approx(true_w, abs=0.06) and b == pytest.approx(true_b, abs=0.05)

    # the mean log loss's gradient (by finite differences) vanishes at the fit
    def loss(theta):
        z = x @ theta[:2] + theta[2]
        return np.mean(np.logaddexp(0, z) - y * z)
    theta = np.array([*w, b])
    for i in range(3):
        h = np.zeros(3)
        h[i] = 1e-5
        assert (loss(theta + h) - loss(theta - h)) / 2e-5 == pytest.approx(0.0, abs=1e-7)


def synthetic_flights(rng, count=300):
    """Flights whose epistemic spread rises in the 2 s before a crash (a third crash)."""
    flights = []
    for index in range(count):
        length = int(rng.integers(100, 300))
        crashed = index % 3 == 0
        epistemic = rng.lognormal(-3, 0.3, length)
        if crashed:
            epistemic[-100:] *= np.linspace(1, 6, 100)
        terms = np.column_stack([rng.normal(size=length), epistemic,
                                 rng.lognormal(0, 0.2, length)])
        flights.append((terms, crashed))
    return flights


def test_a_fitted_alarm_keeps_its_false_alarm_rate_and_warns_of_crashes():
    rng = np.random.default_rng(2)
    cal = fit_alarm(synthetic_flights(rng), 50.0, 'synthetic', false_alarm_rate=0.05)
    quiet, warned, crashes = [], 0, 0
    for terms, crashed in synthetic_flights(rng):   # fresh flights: not the fitted ones
        risk = crash_risk(cal, flight_features(terms, cal.window))
        if crashed:
            crashes += 1
            warned += bool((risk[:-25] >= cal.threshold).any())   # >= 0.5 s ahead
        else:
            quiet.append(risk)
    quiet = np.concatenate(quiet)
    assert np.mean(quiet >= cal.threshold) == pytest.approx(0.05, abs=0.02)
    assert warned / crashes > 0.9
    assert cal.weights[FEATURES.index('log_max_epistemic_std_window')] > 0


def test_an_alarm_is_not_fitted_without_both_crashed_and_quiet_flights():
    flights = synthetic_flights(np.random.default_rng(0))
    crashed = [f for f in flights if f[1]]
    quiet = [f for f in flights if not f[1]]
    for only, crashes in ((crashed, len(crashed)), (quiet, 0)):
        with pytest.raises(ValueError, match=f'has {crashes} crashed of {len(only)}'):
            fit_alarm(only, 50.0, 'these flights')


def test_a_calibration_round_trips_through_metadata_and_refuses_nonsense():
    cal = calibration()
    assert calibration_from_metadata({CALIBRATION_KEY: cal.to_dict()}) == cal
    assert calibration_from_metadata({}) is None and calibration_from_metadata(None) is None
    broken = {**cal.to_dict(), 'threshold': 2.0}
    with pytest.raises(ValueError):
        calibration_from_metadata({CALIBRATION_KEY: broken})
    with pytest.raises(ValueError):
        calibration_from_metadata({CALIBRATION_KEY: {'weights': [1.0]}})
    with pytest.raises(ValueError):
        calibration(weights=(1.0, float('nan'), 0.0, 0.0, 0.0))


def flight_log_of(flights, member_rise: bool):
    """Return a FlightLog of synthetic flights; member spread rises before a crash if asked."""
    from ua2mdc_ros.logs.flight_log import FlightLog
    rng = np.random.default_rng(9)
    rows = []
    for terms, crashed in flights:
        member = rng.lognormal(-2, 0.1, len(terms))
        if crashed and member_rise:
            member[-100:] *= np.linspace(1, 8, 100)
        rows.append(np.column_stack([terms, member]))
    return FlightLog(np.concatenate(rows).astype(np.float32),
                     np.array([len(t) for t, _ in flights]),
                     np.array(['crashed' if c else 'landed' for _, c in flights]),
                     np.array(['extreme'] * len(flights)), 50.0)


def test_too_few_calibration_crashes_report_the_raw_signals_and_write_nothing(tmp_path):
    """A crowd that crashes too rarely to fit: each raw signal still gets its report."""
    from policies.files.checkpoint import read_checkpoint, save_checkpoint
    from ua2mdc_ros.logs.flight_log import save_flight_log
    fit_script = load_script('fit_alarm')
    rng = np.random.default_rng(3)
    quiet = [f for f in synthetic_flights(rng, 200) if not f[1]]
    one_crash = [next(f for f in synthetic_flights(rng, 6) if f[1])]
    save_flight_log(flight_log_of(quiet + one_crash, True), tmp_path / 'calibration.npz')
    save_flight_log(flight_log_of(synthetic_flights(rng, 60), True), tmp_path / 'report.npz')
    agent = make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0], UA2MDCConfig(hidden_sizes=(8,)))
    save_checkpoint(tmp_path / 'policy.pt', agent)
    before = (tmp_path / 'policy.pt').read_bytes()
    assert fit_script.main([str(tmp_path / 'policy.pt'), '--calibration',
                            str(tmp_path / 'calibration.npz'), '--evaluation',
                            str(tmp_path / 'report.npz'), '--report', str(tmp_path / 'r'),
                            '--write']) == 0
    assert (tmp_path / 'policy.pt').read_bytes() == before       # nothing stored
    assert CALIBRATION_KEY not in read_checkpoint(tmp_path / 'policy.pt').get('metadata', {})
    report = json.loads((tmp_path / 'r' / 'report.json').read_text())
    assert report['calibration'] is None and '1 crashes in' in report['not_fitted']
    rows = report['scenarios']['extreme']['alarm']['0.05']
    # both rise before every crash here; both thresholds hold the calibration's 5 % of quiet time
    for name in ('raw_spread', 'raw_member_spread'):
        assert rows[name]['crashes'] == 20 and rows[name]['recall'] > 0.9
        assert rows[name]['false_alarm_time'] == pytest.approx(0.05, abs=0.02)
    assert 'not fitted' in (tmp_path / 'r' / 'report.md').read_text()
