# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The crash alarm: a calibrated probability, at every decision, of a crash within a horizon.

Not in the paper. Its inputs are the terms each UA2-MDC decision already reports (the mean CVaR,
the epistemic spread across critics, the aleatoric spread of the return quantiles) and a short
history of the epistemic spread. A logistic model, small enough to read:

    features  = [log epistemic_std, log max(epistemic_std over the last `window` decisions),
                 cvar_mean, max(cvar_mean over the window) - cvar_mean (how far the critics'
                 outlook fell), log aleatoric_spread]                 (fixed before any fit)
    crash_risk = sigmoid(weights . (features - feature_mean) / feature_scale + bias)
    alarm      = crash_risk >= threshold

It is fitted on flight logs of calibration flights (their own seeds: never evaluation or test
episodes), with label 1 for the decisions less than `horizon_s` before a crash, so crash_risk
reads "probability of a crash within horizon_s". The threshold is the risk exceeded by
`false_alarm_rate` of the decisions of calibration flights that did not crash: the share of
ordinary flight time an operator would spend under alarm. The calibration lives in the
checkpoint's metadata (CALIBRATION_KEY); a checkpoint without one publishes no risk and no alarm.
Numpy only: the ONNX backend runs it as it is.
"""

from collections import deque
from dataclasses import asdict, dataclass
import math
from typing import Optional, Sequence, Tuple

import numpy as np

CALIBRATION_KEY = 'crash_alarm'      # what a checkpoint's metadata calls the calibration
FEATURES = ('log_epistemic_std', 'log_max_epistemic_std_window', 'cvar_mean',
            'cvar_drop_window', 'log_aleatoric_spread')
DEFAULT_WINDOW = 25          # decisions of history: 0.5 s at the simulator's 50 Hz
DEFAULT_HORIZON_S = 2.0      # crash_risk: a crash within this many seconds
DEFAULT_FALSE_ALARM_RATE = 0.01
_LOG_FLOOR = 1e-6            # spreads are >= 0; log of a spread of exactly 0 stays finite


@dataclass(frozen=True)
class AlarmCalibration:
    """A fitted crash alarm, as stored in a checkpoint's metadata."""

    weights: Tuple[float, ...]         # one per FEATURES entry, on standardised features
    bias: float
    feature_mean: Tuple[float, ...]
    feature_scale: Tuple[float, ...]
    window: int                        # decisions of epistemic history (the max feature)
    horizon_s: float                   # crash_risk is the probability of a crash within it
    step_hz: float                     # the decision rate of the flights it was fitted on
    threshold: float                   # alarm when crash_risk >= threshold
    false_alarm_rate: float            # share of calibration non-crash time above threshold
    fitted_on: str                     # which flights, in words

    def __post_init__(self):
        n = len(FEATURES)
        if not (len(self.weights) == len(self.feature_mean) == len(self.feature_scale) == n):
            raise ValueError(f'an alarm calibration needs {n} weights, means and scales')
        values = [*self.weights, self.bias, *self.feature_mean, *self.feature_scale,
                  self.horizon_s, self.step_hz, self.threshold, self.false_alarm_rate]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError('an alarm calibration holds finite numbers only')
        if min(self.feature_scale) <= 0 or self.window < 1 or self.horizon_s <= 0 or \
                self.step_hz <= 0 or not 0.0 <= self.threshold <= 1.0 or \
                not 0.0 < self.false_alarm_rate < 1.0:
            raise ValueError('an alarm calibration needs scales > 0, window >= 1, horizon and '
                             'step rate > 0, threshold in [0, 1], false-alarm rate in (0, 1)')

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'AlarmCalibration':
        """Rebuild a stored calibration; ValueError naming what is wrong with it."""
        try:
            return cls(weights=tuple(float(w) for w in data['weights']),
                       bias=float(data['bias']),
                       feature_mean=tuple(float(m) for m in data['feature_mean']),
                       feature_scale=tuple(float(s) for s in data['feature_scale']),
                       window=int(data['window']), horizon_s=float(data['horizon_s']),
                       step_hz=float(data['step_hz']), threshold=float(data['threshold']),
                       false_alarm_rate=float(data['false_alarm_rate']),
                       fitted_on=str(data['fitted_on']))
        except (KeyError, TypeError) as error:
            raise ValueError(f'malformed crash alarm calibration: {error!r}') from None


def flight_features(terms: np.ndarray, window: int) -> np.ndarray:
    """
    FEATURES of every decision of one flight, from its terms (T, 3): cvar, epistemic, aleatoric.

    Causal: decision t sees decisions t - window + 1 .. t of this flight only (CrashAlarm, the
    live version, gives the same numbers one decision at a time).
    """
    cvar, epistemic, aleatoric = (terms[:, i].astype(np.float64) for i in range(3))
    return np.stack([np.log(np.maximum(epistemic, _LOG_FLOOR)),
                     np.log(np.maximum(_running_max(epistemic, window), _LOG_FLOOR)), cvar,
                     _running_max(cvar, window) - cvar,
                     np.log(np.maximum(aleatoric, _LOG_FLOOR))], axis=1)


def _running_max(values: np.ndarray, window: int) -> np.ndarray:
    """Max of values[t - window + 1 .. t] for every t (fewer at the start)."""
    if not len(values):
        return values
    padded = np.concatenate([np.full(window - 1, -np.inf), values])
    return np.lib.stride_tricks.sliding_window_view(padded, window)[:len(values)].max(axis=1)


def crash_risk(calibration: AlarmCalibration, features: np.ndarray) -> np.ndarray:
    """Crash risk of feature rows (T, len(FEATURES)) -> (T,) in [0, 1]."""
    z = (features - np.asarray(calibration.feature_mean)) / np.asarray(calibration.feature_scale)
    return _sigmoid(z @ np.asarray(calibration.weights) + calibration.bias)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))   # = 1 / (1 + exp(-x)), without overflow


class CrashAlarm:
    """
    The alarm flown live: one decision's terms in, (crash_risk, alarm) out.

    reset() at the start of each flight (the policy node does it on an episode's start event),
    so the history window never spans two flights.
    """

    def __init__(self, calibration: AlarmCalibration):
        self.calibration = calibration
        self.recent = deque(maxlen=calibration.window)   # (epistemic_std, cvar_mean)

    def reset(self) -> None:
        self.recent.clear()

    def update(self, cvar_mean: float, epistemic_std: float,
               aleatoric_spread: float) -> Tuple[float, bool]:
        if not all(math.isfinite(v) for v in (cvar_mean, epistemic_std, aleatoric_spread)):
            # no number to judge by; policy_runtime counts such a decision as a bad command
            return float('nan'), False
        # flight_features' formula one decision at a time (a test holds them equal): building
        # the window's arrays at every decision measured 7x slower (340 against 50 us)
        self.recent.append((epistemic_std, cvar_mean))
        most_epistemic = max(e for e, _ in self.recent)
        best_cvar = max(c for _, c in self.recent)
        features = np.array([[math.log(max(epistemic_std, _LOG_FLOOR)),
                              math.log(max(most_epistemic, _LOG_FLOOR)), cvar_mean,
                              best_cvar - cvar_mean,
                              math.log(max(aleatoric_spread, _LOG_FLOOR))]])
        risk = float(crash_risk(self.calibration, features)[0])
        return risk, risk >= self.calibration.threshold


def crash_labels(length: int, crashed: bool, horizon_steps: int) -> np.ndarray:
    """1 for the decisions of a flight that come less than horizon_steps before its crash."""
    labels = np.zeros(length, dtype=bool)
    if crashed:
        labels[max(0, length - horizon_steps):] = True
    return labels


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-4,
                 iterations: int = 50) -> Tuple[np.ndarray, float]:
    """
    Logistic regression by Newton's method (iteratively reweighted least squares).

    Minimises the mean log loss plus l2/2 |w|^2 (the bias is not penalised) over rows x (n, d)
    and labels y (n,) in {0, 1}. -> (w (d,), b).
    """
    n, d = x.shape
    design = np.hstack([x, np.ones((n, 1))])
    theta = np.zeros(d + 1)
    penalty = np.diag([l2] * d + [0.0])
    for _ in range(iterations):
        p = _sigmoid(design @ theta)
        gradient = design.T @ (p - y) / n + penalty @ theta
        hessian = (design * (p * (1 - p))[:, None]).T @ design / n + penalty
        step = np.linalg.solve(hessian + 1e-12 * np.eye(d + 1), gradient)
        theta -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    return theta[:d], float(theta[d])


def threshold_for(risks_without_crash: np.ndarray, false_alarm_rate: float) -> float:
    """Return the risk that `false_alarm_rate` of the decisions of crash-free flights exceed."""
    return float(np.quantile(risks_without_crash, 1.0 - false_alarm_rate))


def fit_alarm(flights: Sequence[Tuple[np.ndarray, bool]], step_hz: float, fitted_on: str,
              window: int = DEFAULT_WINDOW, horizon_s: float = DEFAULT_HORIZON_S,
              false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
              l2: float = 1e-4) -> AlarmCalibration:
    """Fit the alarm on calibration flights [(terms (T, 3), crashed)]."""
    crashes = sum(bool(crashed) for _, crashed in flights)
    if not 0 < crashes < len(flights):   # the labels need crashes, the threshold quiet flights
        raise ValueError(f'fitting an alarm needs flights with and without a crash; {fitted_on} '
                         f'has {crashes} crashed of {len(flights)}')
    horizon_steps = int(round(horizon_s * step_hz))
    features = [flight_features(terms, window) for terms, _ in flights]
    labels = [crash_labels(len(terms), crashed, horizon_steps) for terms, crashed in flights]
    x, y = np.concatenate(features), np.concatenate(labels).astype(np.float64)
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale[scale == 0] = 1.0
    weights, bias = fit_logistic((x - mean) / scale, y, l2)
    calibration = AlarmCalibration(tuple(weights.tolist()), bias, tuple(mean.tolist()),
                                   tuple(scale.tolist()), window, horizon_s, step_hz, 0.5,
                                   false_alarm_rate, fitted_on)
    quiet = np.concatenate([f for f, (_, crashed) in zip(features, flights) if not crashed])
    threshold = threshold_for(crash_risk(calibration, quiet), false_alarm_rate)
    return AlarmCalibration(**{**calibration.to_dict(), 'threshold': threshold})


def calibration_from_metadata(metadata: Optional[dict]) -> Optional[AlarmCalibration]:
    """Return a checkpoint's alarm calibration, None if it has none; ValueError if malformed."""
    stored = (metadata or {}).get(CALIBRATION_KEY)
    return None if stored is None else AlarmCalibration.from_dict(stored)
