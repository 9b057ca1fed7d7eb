# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The vehicle interface, ROS-free: how flat float vectors describe themselves.

Every Float32MultiArray of this package follows one convention: each entry of layout.dim names
one consecutive segment of `data`, dim.label = the segment's name, dim.size = its length,
dim.stride = its length too; the segments together cover `data` exactly. A reader looks segments
up by label, so it needs no knowledge of the vehicle, and checks the total length.

Topics (relative names live under the vehicle namespace, default /lander):
    observation  [observation: n]
    command      [command: m]
    transition   [obs: n, action: m, reward: 1, next_obs: n, terminated: 1, truncated: 1,
                  seq: 1 (optional)]
    conditions   [wind_power: 1, turbulence_power: 1]
    uncertainty and /ua2mdc/uncertainty  [cvar_mean, epistemic_std, ucb_score,
                  aleatoric_spread, candidate_spread, alpha, ucb_lambda, weights_version,
                  explore]: 1 each, and an empty segment 'vehicle:<namespace>' naming the vehicle
`seq` numbers a vehicle's transitions 0, 1, 2, ... modulo SEQUENCE_MODULUS (2**24, the largest
range a float32 holds exactly), so the trainer can count the ones that never arrived.
Weights travel as UInt8MultiArray [hmac: 32, header: h, checkpoint: k], signed by the trainer
(ua2mdc_ros.wire.weights_auth).
"""

import json
import math
from typing import Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np
from policies.decisions import DecisionDiagnostics
from policies.limits import MAX_ACTION_DIM, MAX_OBS_DIM, same_vehicle

OBSERVATION_LABEL = 'observation'
COMMAND_LABEL = 'command'
TRANSITION_LABELS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')
CONDITION_LABELS = ('wind_power', 'turbulence_power')
SEQUENCE_LABEL = 'seq'
SEQUENCE_MODULUS = 1 << 24
UNCERTAINTY_LABELS = DecisionDiagnostics._fields + ('weights_version', 'explore')
# after those, from a policy with a calibrated crash alarm only (policies/safety/alarm.py)
ALARM_LABELS = ('crash_risk', 'alarm')
VEHICLE_PREFIX = 'vehicle:'


class InterfaceError(ValueError):
    """A message that does not follow the vehicle interface."""


Segments = List[Tuple[str, int]]


def encode_segments(named_values: Iterable[Tuple[str, Sequence[float]]]
                    ) -> Tuple[Segments, np.ndarray]:
    """[(label, values)] -> ([(label, size)], flat float32 data)."""
    layout, parts = [], []
    for label, values in named_values:
        array = np.asarray(values, dtype=np.float32).reshape(-1)
        layout.append((label, int(array.size)))
        parts.append(array)
    data = np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)
    return layout, data


def decode_segments(layout: Segments, data: Sequence[float], required: Sequence[str]
                    ) -> Dict[str, np.ndarray]:
    """Split data by its layout; every label in `required` must be present, all values finite."""
    data = np.asarray(data, dtype=np.float32)
    total = sum(size for _, size in layout)
    if total != data.size:
        raise InterfaceError(f'layout sizes add up to {total}, data has {data.size} values')
    segments, offset = {}, 0
    for label, size in layout:
        if label in segments:
            raise InterfaceError(f'segment {label!r} appears twice')
        segments[label] = data[offset:offset + size]
        offset += size
    missing = [label for label in required if label not in segments]
    if missing:
        raise InterfaceError(f'missing segments {missing}; got {[l for l, _ in layout]}')
    for label in required:
        if not np.all(np.isfinite(segments[label])):
            raise InterfaceError(f'segment {label!r} has non-finite values')
    return segments


def decode_vector(layout: Segments, data: Sequence[float], label: str,
                  expected_size: int = None) -> np.ndarray:
    """
    Decode a single-segment message (observation, command).

    An empty layout is accepted as one unnamed segment, so plain publishers (ros2 topic pub) can
    speak to the nodes.
    """
    if not layout:
        layout = [(label, len(data))]
    vector = decode_segments(layout, data, [label])[label]
    if expected_size is not None and vector.size != expected_size:
        raise InterfaceError(f'{label} has {vector.size} values, expected {expected_size}')
    return vector


class DecodedTransition(NamedTuple):
    # policies.transition.Transition's fields, then seq (a NamedTuple cannot extend another);
    # ua2mdc_ros.runtime.vehicle_intake checks it and keeps the Transition part
    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    seq: Optional[int]      # None: the vehicle does not number its transitions


def encode_transition(obs, action, reward: float, next_obs, terminated: bool,
                      truncated: bool, seq: Optional[int] = None) -> Tuple[Segments, np.ndarray]:
    """
    Encode a transition message.

    seq (the vehicle's count of transitions sent before this one) is sent modulo SEQUENCE_MODULUS.
    """
    values = [obs, action, [reward], next_obs, [float(terminated)], [float(truncated)]]
    labels = list(TRANSITION_LABELS)
    if seq is not None:
        labels.append(SEQUENCE_LABEL)
        values.append([float(int(seq) % SEQUENCE_MODULUS)])
    return encode_segments(zip(labels, values))


def decode_transition(layout: Segments, data: Sequence[float]) -> DecodedTransition:
    """Decode a transition message into a DecodedTransition; raises InterfaceError."""
    s = decode_segments(layout, data, TRANSITION_LABELS)
    for flag in ('reward', 'terminated', 'truncated'):
        if s[flag].size != 1:
            raise InterfaceError(f'{flag} must hold 1 value, got {s[flag].size}')
    if s['obs'].size != s['next_obs'].size or s['obs'].size == 0 or s['action'].size == 0:
        raise InterfaceError('obs and next_obs must be non-empty and of one size; '
                             'action non-empty')
    seq = None
    if SEQUENCE_LABEL in s:
        values = s[SEQUENCE_LABEL]
        if values.size != 1 or not np.isfinite(values[0]) or values[0] < 0 or \
                values[0] >= SEQUENCE_MODULUS or values[0] != np.floor(values[0]):
            raise InterfaceError(f'seq must be one whole number in [0, {SEQUENCE_MODULUS}), '
                                 f'got {values.tolist()}')
        seq = int(values[0])
    return DecodedTransition(s['obs'], s['action'], float(s['reward'][0]), s['next_obs'],
                             bool(s['terminated'][0] > 0.5), bool(s['truncated'][0] > 0.5), seq)


def encode_uncertainty(diagnostics: DecisionDiagnostics, weights_version: int,
                       explore: bool, vehicle: Optional[str] = None,
                       alarm: Optional[Tuple[float, bool]] = None
                       ) -> Tuple[Segments, np.ndarray]:
    """
    One decision's terms; `vehicle` (its namespace) travels as an empty segment's label.

    alarm: (crash_risk, alarm on) of a calibrated crash alarm, as two more segments; None (no
    calibration) sends neither.
    """
    values = list(diagnostics) + [float(weights_version), float(explore)]
    segments = [(label, [v]) for label, v in zip(UNCERTAINTY_LABELS, values)]
    if alarm is not None:
        risk, on = alarm
        segments += [(label, [v]) for label, v in zip(ALARM_LABELS, (float(risk), float(on)))]
    if vehicle is not None:
        segments.append((VEHICLE_PREFIX + vehicle, []))
    return encode_segments(segments)


def vehicle_of(layout: Segments) -> Optional[str]:
    """Return the vehicle an uncertainty message names, or None."""
    for label, _ in layout:
        if label.startswith(VEHICLE_PREFIX):
            return label[len(VEHICLE_PREFIX):]
    return None


def episode_event(event: str, **fields) -> str:
    """Episode events travel as std_msgs/String holding one JSON object."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in fields.items()}
    return json.dumps({'event': event, **clean}, sort_keys=True)


MAX_EVENT_CHARS = 4096
# 'start' / 'end': an episode's; 'hold': a paced lock-step vehicle waits for the trainer (the
# policy stands by, no fallback); 'stop': the vehicle has finished (the policy stands by)
EVENT_KINDS = ('start', 'end', 'hold', 'stop')
OUTCOMES = ('crashed', 'landed', 'timed_out')
MAX_EVENT_INTEGER = 2**53        # counts beyond this are not counts (and not exact as floats)


def _integer(value, low: int, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        abs(value) < 1e30 and math.isfinite(value)


# the fields an event may carry, each with its check: every one is checked before any reader
# uses it, so no JSON value (a huge integer, Infinity, a string) reaches a counter or a float
EVENT_FIELDS = {
    'episode': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'steps': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'fallbacks': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'return': lambda v: v is None or _finite(v),
    'wind_power': lambda v: v is None or _finite(v),
    'turbulence_power': lambda v: v is None or _finite(v),
    'held_s': _finite,
    'outcome': lambda v: v in OUTCOMES,
    'success': lambda v: isinstance(v, bool),
    'observation_size': lambda v: _integer(v, 1, MAX_OBS_DIM),
    'action_low': lambda v: isinstance(v, list) and 1 <= len(v) <= MAX_ACTION_DIM
    and all(map(_finite, v)),
    'action_high': lambda v: isinstance(v, list) and 1 <= len(v) <= MAX_ACTION_DIM
    and all(map(_finite, v)),
    # validation (ua2mdc_ros.wire.validation_request): a vehicle that can fly it says so in its
    # start events; a validation episode's events name the request and which episode they are
    'can_validate': lambda v: isinstance(v, bool),
    # the end of its last training episode, after which it awaits the trainer's word: a
    # validation request (one due there) or a stop request
    'last': lambda v: isinstance(v, bool),
    'validation': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'validation_episode': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'validation_episodes': lambda v: _integer(v, 1, MAX_EVENT_INTEGER),
    'scenario': lambda v: isinstance(v, str) and 1 <= len(v) <= 64,
    'seed': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
    'weights_version': lambda v: _integer(v, 0, MAX_EVENT_INTEGER),
}


def parse_episode_event(text: str) -> dict:
    """
    One episode event.

    Refused (InterfaceError) when over MAX_EVENT_CHARS, not a JSON object, with an 'event' not
    in EVENT_KINDS, or with a known field (EVENT_FIELDS) out of its type or range. Fields are
    optional; unknown ones are passed on unread.
    """
    if not isinstance(text, str) or len(text) > MAX_EVENT_CHARS:
        raise InterfaceError(f'episode event over {MAX_EVENT_CHARS} characters, refused')
    try:
        event = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as error:
        # ValueError: an integer literal too long for Python to convert
        raise InterfaceError(f'episode event is not JSON: {str(error)[:80]}') from None
    if not isinstance(event, dict) or event.get('event') not in EVENT_KINDS:
        raise InterfaceError(f"episode event needs 'event': one of {', '.join(EVENT_KINDS)}, "
                             f'got {text[:80]!r}')
    for name, check in EVENT_FIELDS.items():
        if name in event and not check(event[name]):
            raise InterfaceError(f'episode event field {name!r} out of type or range: '
                                 f'{str(event[name])[:40]!r}')
    return event


def check_vehicle(agent, obs_dim: int, action_low, action_high,
                  whose: str = 'this vehicle has') -> None:
    """Raise ValueError unless the agent is for obs_dim observations and the bounds given."""
    if not same_vehicle(agent.obs_dim, agent.action_low, agent.action_high, obs_dim,
                        action_low, action_high):
        raise ValueError(
            f'policy is for {agent.obs_dim} observations and actions in '
            f'{agent.action_low}..{agent.action_high}; {whose} {obs_dim} and '
            f'{list(action_low)}..{list(action_high)}')
