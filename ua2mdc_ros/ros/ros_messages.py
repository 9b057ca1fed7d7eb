# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""std_msgs conversions for the vehicle interface (see ua2mdc_ros.wire.interface)."""

from typing import Tuple

import numpy as np
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, UInt8MultiArray
from ua2mdc_ros.wire.interface import Segments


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
