# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The operator's log of landings, ROS-free.

What `monitor` prints live and what `ua2mdc_ros.logs.recording` prints again from a flight
recording.

    log = LandingLog()
    log.on_uncertainty(values, t)     # each decision: {'cvar_mean': ..., 'alarm': ...}, time s
    line = log.on_episode(event, t)   # an episode event; a landing line at 'end', else None
    log.summary_line()                # after some landings

A policy with a calibrated crash alarm (policies/safety/alarm.py) adds 'alarm' to its decisions; a
landing's line then says when the alarm first came on, in seconds before the landing's end
(the warning an operator had), and the summary how many crashes were warned.

End events need 'outcome' (crashed, landed or timed_out), 'return' and 'steps'; wind,
turbulence and success are optional, shown when present.
"""

import math
from typing import Dict, List, Optional

import numpy as np

SHOWN = ('cvar_mean', 'epistemic_std', 'aleatoric_spread')
OUTCOMES = ('landed', 'crashed', 'timed_out')


def decision_values(segments: Dict[str, np.ndarray]) -> Dict[str, float]:
    """Return what the log keeps of one decoded uncertainty message: SHOWN, and its alarm."""
    values = {k: float(segments[k][0]) for k in SHOWN}
    alarm = segments.get('alarm')
    if alarm is not None and alarm.size == 1 and np.isfinite(alarm[0]):
        values['alarm'] = float(alarm[0])   # a policy with a calibrated crash alarm
    return values


def _number(event: dict, key: str) -> Optional[float]:
    value = event.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        return None
    return float(value)


class LandingLog:
    def __init__(self):
        self.current: Dict[str, List[float]] = {k: [] for k in SHOWN}
        self.first_alarm: Optional[float] = None   # time the alarm first came on this flight
        self.alarmed = False                         # some decision of this flight had 'alarm'
        self.landings: List[dict] = []
        self.validation_landings: List[dict] = []   # flown for a trainer's validation

    def on_uncertainty(self, values: Dict[str, float], time_s: Optional[float] = None) -> None:
        for key in SHOWN:
            self.current[key].append(float(values[key]))
        if 'alarm' in values:
            self.alarmed = True
            if values['alarm'] > 0.5 and self.first_alarm is None:
                self.first_alarm = time_s

    def forget_flight(self) -> None:
        self.current = {k: [] for k in SHOWN}
        self.first_alarm, self.alarmed = None, False

    def on_episode(self, event: dict, time_s: Optional[float] = None) -> Optional[str]:
        """Start: forget the decisions so far. End: record the landing, return its line."""
        if event.get('event') == 'start':
            self.forget_flight()
            return None
        if event.get('event') != 'end':   # 'hold' and 'stop' say nothing about landings
            return None
        means = {k: float(np.mean(v)) if v else float('nan') for k, v in self.current.items()}
        warning = None
        if self.first_alarm is not None and time_s is not None:
            warning = max(0.0, time_s - self.first_alarm)
        alarm = {'alarm_calibrated': self.alarmed, 'alarm': self.first_alarm is not None,
                 'warning_s': warning}
        self.forget_flight()
        outcome = event.get('outcome') if event.get('outcome') in OUTCOMES else 'unknown'
        landing = {'episode': event.get('episode', len(self.landings) + 1), 'outcome': outcome,
                   'return': _number(event, 'return'), 'steps': _number(event, 'steps'),
                   'success': event.get('success') is True,
                   'wind_power': _number(event, 'wind_power'),
                   'turbulence_power': _number(event, 'turbulence_power'), **means, **alarm}
        if 'validation' in event:   # a trainer's validation: shown, kept apart from the flight
            self.validation_landings.append(landing)
            return (f"validation {event['validation']} episode "
                    f"{event.get('validation_episode', 0) + 1}/"
                    f"{event.get('validation_episodes', '?')}: " + self.landing_line(landing))
        self.landings.append(landing)
        return self.landing_line(landing)

    @staticmethod
    def landing_line(landing: dict) -> str:
        def shown(value, digits):
            return '-' if value is None else f'{value:.{digits}f}'
        conditions = ''
        if landing['wind_power'] is not None or landing['turbulence_power'] is not None:
            conditions = (f", wind {shown(landing['wind_power'], 1)}, turbulence "
                          f"{shown(landing['turbulence_power'], 2)}")
        steps = '-' if landing['steps'] is None else f"{landing['steps']:.0f}"
        return (f"landing {landing['episode']}: {landing['outcome'].upper()}"
                f"{' (success)' if landing['success'] else ''}, return "
                f"{shown(landing['return'], 1)}, {steps} steps{conditions} | mean CVaR "
                f"{landing['cvar_mean']:.1f}, epistemic {landing['epistemic_std']:.2f}, "
                f"aleatoric {landing['aleatoric_spread']:.2f}{LandingLog.alarm_text(landing)}")

    @staticmethod
    def alarm_text(landing: dict) -> str:
        if not landing.get('alarm_calibrated'):
            return ''
        if not landing['alarm']:
            return ' | no crash alarm'
        when = '' if landing['warning_s'] is None else \
            f" {landing['warning_s']:.1f} s before the end"
        return f' | CRASH ALARM{when}'

    def summary_line(self) -> str:
        e = self.landings
        count = {o: sum(x['outcome'] == o for x in e) for o in OUTCOMES}
        returns = [x['return'] for x in e if x['return'] is not None]

        def mean(key):
            values = [x[key] for x in e if not math.isnan(x[key])]
            return float(np.mean(values)) if values else float('nan')
        return (f"summary of {len(e)} landings: {sum(x['success'] for x in e)} successes, "
                f"{count['landed']} landed, {count['crashed']} crashed, {count['timed_out']} "
                f'timed out; mean return '
                f"{np.mean(returns) if returns else float('nan'):.1f}; mean epistemic spread "
                f"{mean('epistemic_std'):.2f}, mean aleatoric spread "
                f"{mean('aleatoric_spread'):.2f}, mean CVaR {mean('cvar_mean'):.1f}"
                f'{self.alarm_summary()}')

    def alarm_summary(self) -> str:
        calibrated = [x for x in self.landings if x.get('alarm_calibrated')]
        if not calibrated:
            return ''
        crashes = [x for x in calibrated if x['outcome'] == 'crashed']
        others = [x for x in calibrated if x['outcome'] != 'crashed']
        return (f"; crash alarm before {sum(x['alarm'] for x in crashes)} of {len(crashes)} "
                f"crashes and in {sum(x['alarm'] for x in others)} of {len(others)} other "
                'landings')
