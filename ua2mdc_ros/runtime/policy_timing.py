# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The policy node's clocks: its decision latencies and its input watchdog's ticks."""

import collections
from typing import Optional

import numpy as np


class LatencyWindow:
    """
    A window of decision latencies inside the node.

    The last `size` observation-to-command times inside the node, for the p50 / p99 that
    the diagnostics report (what the node itself adds to a vehicle's control loop).
    """

    def __init__(self, size: int = 500):
        self.samples = collections.deque(maxlen=size)

    def record(self, seconds: float) -> None:
        self.samples.append(seconds)

    def summary(self) -> dict:
        if not self.samples:
            return {}
        ms = np.array(self.samples) * 1e3
        return {'in_node_ms_p50': float(np.percentile(ms, 50)),
                'in_node_ms_p99': float(np.percentile(ms, 99)),
                'in_node_samples': len(ms)}


class WatchdogClock:
    """
    Tell the input watchdog's ticks that come on time from those that come late.

    A late tick means this process itself was stalled (a long callback, no CPU): what the
    vehicle sent meanwhile may still wait in the node's queue, and an executor runs due timers
    before waiting messages, so judging the vehicle lost then would be judging it by the
    node's own stall. Such a tick is counted (late_ticks) and the verdict waits for the next.
    """

    def __init__(self, period: float):
        self.period = float(period)
        self.last_tick: Optional[float] = None
        self.late_ticks = 0

    def on_time(self, now: float) -> bool:
        """Record a tick at `now`; False when it came over two periods after the last one."""
        late = self.last_tick is not None and now - self.last_tick > 2 * self.period
        self.last_tick = now
        self.late_ticks += late
        return not late
