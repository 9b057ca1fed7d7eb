# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The operator's log of landings, ROS-free.

What `monitor` prints live and what `ua2mdc_ros.recording` prints again from a flight recording.

    log = LandingLog()
    log.on_uncertainty(values)        # each decision: {'cvar_mean': ..., 'epistemic_std': ...}
    line = log.on_episode(event)      # an episode event; a landing line at 'end', else None
    log.summary_line()                # after some landings

End events need 'outcome' (crashed, landed or timed_out), 'return' and 'steps'; wind,
turbulence and success are optional, shown when present.
"""

import math
from typing import Dict, List, Optional

import numpy as np

SHOWN = ('cvar_mean', 'epistemic_std', 'aleatoric_spread')
OUTCOMES = ('landed', 'crashed', 'timed_out')


def _number(event: dict, key: str) -> Optional[float]:
    value = event.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        return None
    return float(value)


class LandingLog:
    def __init__(self):
        self.current: Dict[str, List[float]] = {k: [] for k in SHOWN}
        self.landings: List[dict] = []

    def on_uncertainty(self, values: Dict[str, float]) -> None:
        for key in SHOWN:
            self.current[key].append(float(values[key]))

    def on_episode(self, event: dict) -> Optional[str]:
        """Start: forget the decisions so far. End: record the landing, return its line."""
        if event.get('event') == 'start':
            self.current = {k: [] for k in SHOWN}
            return None
        if event.get('event') != 'end':   # 'hold' and 'stop' say nothing about landings
            return None
        means = {k: float(np.mean(v)) if v else float('nan') for k, v in self.current.items()}
        self.current = {k: [] for k in SHOWN}
        outcome = event.get('outcome') if event.get('outcome') in OUTCOMES else 'unknown'
        landing = {'episode': event.get('episode', len(self.landings) + 1), 'outcome': outcome,
                   'return': _number(event, 'return'), 'steps': _number(event, 'steps'),
                   'success': event.get('success') is True,
                   'wind_power': _number(event, 'wind_power'),
                   'turbulence_power': _number(event, 'turbulence_power'), **means}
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
                f"aleatoric {landing['aleatoric_spread']:.2f}")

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
                f"{mean('aleatoric_spread'):.2f}, mean CVaR {mean('cvar_mean'):.1f}")
