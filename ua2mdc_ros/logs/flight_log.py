# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Flight logs: what each deployed decision knew, step by step, and how each flight ended.

`evaluate --flight-log FILE` writes one for the flights it flies; scripts/fit_alarm.py fits the
crash alarm (policies/safety/alarm.py) on them and reports on others. A log is a compressed .npz:

    terms      (decisions, 4) float32: cvar_mean, epistemic_std, aleatoric_spread and
               member_spread (a crowd's members' disagreement, policies/safety/crowd.py; 0 for a
               single policy) per decision; logs written before member_spread read as 0
    lengths    (flights,) int: decisions of each flight, in order
    outcomes   (flights,) str: crashed | landed | timed_out | ...
    scenarios  (flights,) str: the wind scenario of each flight
    step_hz    the decision rate (the simulator's 50 Hz)
"""

from pathlib import Path
from typing import List, NamedTuple

import numpy as np

# the columns of `terms`; the crash alarm (policies/safety/alarm.py) reads the first three
TERMS = ('cvar_mean', 'epistemic_std', 'aleatoric_spread', 'member_spread')


class FlightLog(NamedTuple):
    terms: np.ndarray
    lengths: np.ndarray
    outcomes: np.ndarray
    scenarios: np.ndarray
    step_hz: float

    def flights(self):
        """Yield (terms of one flight (T, len(TERMS)), outcome, scenario), in order."""
        ends = np.cumsum(self.lengths)
        for end, length, outcome, scenario in zip(ends, self.lengths, self.outcomes,
                                                  self.scenarios):
            yield self.terms[end - length:end], str(outcome), str(scenario)

    def only(self, scenario: str) -> 'FlightLog':
        """Return the flights of one scenario."""
        keep = self.scenarios == scenario
        rows = np.repeat(keep, self.lengths)
        return FlightLog(self.terms[rows], self.lengths[keep], self.outcomes[keep],
                         self.scenarios[keep], self.step_hz)


class FlightLogger:
    """An observer for run_episode (evaluate): keeps each decision's terms, by scenario."""

    def __init__(self, step_hz: float = 50.0):
        self.step_hz = step_hz
        self.rows: List[tuple] = []
        self.lengths: List[int] = []
        self.outcomes: List[str] = []
        self.scenarios: List[str] = []
        self.scenario = ''
        self.length = 0

    def start_scenario(self, scenario: str) -> None:
        self.scenario = scenario

    def on_reset(self, obs, info) -> None:
        self.length = 0

    def on_step(self, obs, action, diagnostics, reward, next_obs, terminated, truncated,
                info) -> None:
        self.rows.append((diagnostics.cvar_mean, diagnostics.epistemic_std,
                          diagnostics.aleatoric_spread, diagnostics.member_spread))
        self.length += 1
        if terminated or truncated:
            self.lengths.append(self.length)
            self.outcomes.append(str(info['outcome']))
            self.scenarios.append(self.scenario)

    def log(self) -> FlightLog:
        return FlightLog(np.asarray(self.rows, dtype=np.float32).reshape(-1, len(TERMS)),
                         np.asarray(self.lengths, dtype=np.int64),
                         np.asarray(self.outcomes), np.asarray(self.scenarios), self.step_hz)


def save_flight_log(log: FlightLog, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'wb') as handle:   # a name without .npz stays as given
        np.savez_compressed(handle, terms=log.terms, lengths=log.lengths,
                            outcomes=log.outcomes, scenarios=log.scenarios,
                            step_hz=np.float64(log.step_hz))


def load_flight_log(path: Path) -> FlightLog:
    with np.load(path, allow_pickle=False) as data:
        terms = data['terms']
        if terms.ndim == 2 and terms.shape[1] == len(TERMS) - 1:   # before member_spread
            terms = np.concatenate([terms, np.zeros((len(terms), 1), terms.dtype)], axis=1)
        log = FlightLog(terms, data['lengths'], data['outcomes'], data['scenarios'],
                        float(data['step_hz']))
    if log.terms.shape != (int(log.lengths.sum()), len(TERMS)):
        raise ValueError(f'{path}: {log.terms.shape[0]} decisions, but its flights have '
                         f'{int(log.lengths.sum())}')
    return log


def join_flight_logs(logs) -> FlightLog:
    logs = list(logs)
    rates = {log.step_hz for log in logs}
    if len(rates) != 1:
        raise ValueError(f'flight logs of different decision rates: {sorted(rates)}')
    return FlightLog(np.concatenate([g.terms for g in logs]),
                     np.concatenate([g.lengths for g in logs]),
                     np.concatenate([g.outcomes for g in logs]),
                     np.concatenate([g.scenarios for g in logs]), rates.pop())
