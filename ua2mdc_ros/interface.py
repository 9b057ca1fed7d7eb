"""The vehicle interface, ROS-free: how flat float vectors describe themselves.

Every Float32MultiArray of this package follows one convention: each entry of layout.dim names
one consecutive segment of `data`, dim.label = the segment's name, dim.size = its length,
dim.stride = its length too; the segments together cover `data` exactly. A reader looks segments
up by label, so it needs no knowledge of the vehicle, and checks the total length.

Topics (relative names live under the vehicle namespace, default /lander):
    observation  [observation: n]
    command      [command: m]
    transition   [obs: n, action: m, reward: 1, next_obs: n, terminated: 1, truncated: 1]
    conditions   [wind_power: 1, turbulence_power: 1]
    /ua2mdc/uncertainty  [cvar_mean, epistemic_std, ucb_score, aleatoric_spread,
                          candidate_spread, alpha, ucb_lambda, weights_version, explore]: 1 each
Weights travel as UInt8MultiArray [hmac: 32, header: h, checkpoint: k], signed by the trainer
(ua2mdc_ros.weights_auth).
"""

import json
import math
from typing import Dict, Iterable, List, Sequence, Tuple

import numpy as np

from policies.diagnostics import DecisionDiagnostics

OBSERVATION_LABEL = 'observation'
COMMAND_LABEL = 'command'
TRANSITION_LABELS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')
CONDITION_LABELS = ('wind_power', 'turbulence_power')
UNCERTAINTY_LABELS = DecisionDiagnostics._fields + ('weights_version', 'explore')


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
    """A single-segment message (observation, command). An empty layout is accepted as one
    unnamed segment, so plain publishers (ros2 topic pub) can speak to the nodes."""
    if not layout:
        layout = [(label, len(data))]
    vector = decode_segments(layout, data, [label])[label]
    if expected_size is not None and vector.size != expected_size:
        raise InterfaceError(f'{label} has {vector.size} values, expected {expected_size}')
    return vector


def encode_transition(obs, action, reward: float, next_obs, terminated: bool,
                      truncated: bool) -> Tuple[Segments, np.ndarray]:
    return encode_segments(zip(TRANSITION_LABELS, (obs, action, [reward], next_obs,
                                                   [float(terminated)], [float(truncated)])))


def decode_transition(layout: Segments, data: Sequence[float]):
    """-> (obs, action, reward, next_obs, terminated, truncated); raises InterfaceError."""
    s = decode_segments(layout, data, TRANSITION_LABELS)
    for flag in ('reward', 'terminated', 'truncated'):
        if s[flag].size != 1:
            raise InterfaceError(f'{flag} must hold 1 value, got {s[flag].size}')
    if s['obs'].size != s['next_obs'].size or s['obs'].size == 0 or s['action'].size == 0:
        raise InterfaceError('obs and next_obs must be non-empty and of one size; '
                             'action non-empty')
    return (s['obs'], s['action'], float(s['reward'][0]), s['next_obs'],
            bool(s['terminated'][0] > 0.5), bool(s['truncated'][0] > 0.5))


def encode_uncertainty(diagnostics: DecisionDiagnostics, weights_version: int,
                       explore: bool) -> Tuple[Segments, np.ndarray]:
    values = list(diagnostics) + [float(weights_version), float(explore)]
    return encode_segments((label, [v]) for label, v in zip(UNCERTAINTY_LABELS, values))


def episode_event(event: str, **fields) -> str:
    """Episode events travel as std_msgs/String holding one JSON object."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in fields.items()}
    return json.dumps({'event': event, **clean}, sort_keys=True)


MAX_EVENT_CHARS = 4096


def parse_episode_event(text: str) -> dict:
    """One episode event; refused (InterfaceError) when over MAX_EVENT_CHARS, not a JSON
    object, or with an 'event' other than 'start' or 'end'. Other fields are the reader's to
    check (they are optional; ua2mdc_ros.landing_log shows how)."""
    if not isinstance(text, str) or len(text) > MAX_EVENT_CHARS:
        raise InterfaceError(f'episode event over {MAX_EVENT_CHARS} characters, refused')
    try:
        event = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise InterfaceError(f'episode event is not JSON: {str(error)[:80]}') from None
    if not isinstance(event, dict) or event.get('event') not in ('start', 'end'):
        raise InterfaceError(f"episode event needs 'event': 'start' or 'end', got {text[:80]!r}")
    return event
