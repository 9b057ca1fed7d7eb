# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""std_msgs conversions for the vehicle interface, and the raw messages our nodes read."""

from typing import Tuple

import numpy as np
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, String, UInt8MultiArray
from ua2mdc_ros.ros.node_helpers import read_message
from ua2mdc_ros.wire.interface import (decode_segments, InterfaceError, MAX_EVENT_CHARS,
                                       parse_episode_event, Segments, UNCERTAINTY_LABELS)

MAX_UNCERTAINTY_BYTES = 4096   # one decision's message is a few hundred bytes


def to_float32_multiarray(layout: Segments, data: np.ndarray) -> Float32MultiArray:
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)
                      for label, size in layout]
    msg.data = np.asarray(data, dtype=np.float32)
    return msg


def from_multiarray(msg) -> Tuple[Segments, np.ndarray]:
    layout = [(dim.label, int(dim.size)) for dim in msg.layout.dim]
    return layout, np.asarray(msg.data, dtype=np.float32)


def to_uint8_multiarray(layout: Segments, payload: bytes) -> UInt8MultiArray:
    msg = UInt8MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)
                      for label, size in layout]
    msg.data = payload
    return msg


def bytes_from_uint8_multiarray(msg: UInt8MultiArray) -> Tuple[Segments, bytes]:
    layout = [(dim.label, int(dim.size)) for dim in msg.layout.dim]
    data = msg.data
    return layout, data.tobytes() if hasattr(data, 'tobytes') else bytes(data)


def read_decision(data: bytes) -> dict:
    """Return one decision of a policy (a raw `uncertainty` message) by label; InterfaceError."""
    segments = decode_segments(*from_multiarray(read_message(
        data, Float32MultiArray, MAX_UNCERTAINTY_BYTES)), UNCERTAINTY_LABELS)
    if any(segments[label].size != 1 for label in UNCERTAINTY_LABELS):
        raise InterfaceError('an uncertainty segment without exactly one value')
    return {label: float(segments[label][0]) for label in UNCERTAINTY_LABELS}


def read_episode_event(data: bytes) -> dict:
    """Return a vehicle's episode event (a raw `episode` message); InterfaceError if refused."""
    if len(data) > 2 * MAX_EVENT_CHARS:
        raise InterfaceError(f'episode event of {len(data):,} bytes, refused')
    return parse_episode_event(read_message(data, String).data)
