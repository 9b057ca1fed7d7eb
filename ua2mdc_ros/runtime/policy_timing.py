# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The policy node's clocks: its decision latencies, its input watchdog's ticks, its vehicle."""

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


class VehicleWatch:
    """
    When the vehicle was last heard, and its own word on why it is quiet.

    Its episode events say it is held by pacing ('hold') or has finished ('stop'); a quiet
    vehicle that said neither is lost, and only a lost vehicle gets the fallback command.
    """

    def __init__(self):
        self.observation_at: Optional[float] = None
        self.held_at: Optional[float] = None
        self.stopped_at: Optional[float] = None

    def note_event(self, kind: str, now: float) -> None:
        if kind == 'hold':
            self.held_at = now
        elif kind == 'stop':
            self.stopped_at = now
        elif kind == 'start':
            self.stopped_at = None

    def state(self, now: float, input_timeout: float) -> str:
        """
        -> 'waiting' (nothing heard yet), 'flying', 'held', 'stopped' or 'lost'.

        Held: a paced lock-step vehicle said it waits for the trainer, within the timeout;
        stopped: it said it has finished.
        """
        last = self.observation_at
        if last is None:
            return 'waiting'
        if now - last <= input_timeout:
            return 'flying'
        if self.stopped_at is not None and self.stopped_at >= last:
            return 'stopped'
        if self.held_at is not None and self.held_at >= last and \
                now - self.held_at <= input_timeout:
            return 'held'
        return 'lost'
