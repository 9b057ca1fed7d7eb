# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""A dependency-free progress line for long runs: episodes done, rates, speed, time left."""

from collections import deque
import sys
import time

from ua2mdc_ros.logs.training_log import outcome_rates


class EpisodeProgress:
    """Prints one line per `every` episodes (or rewrites it in place on a terminal)."""

    def __init__(self, total: int, start: int = 0, window: int = 100, every: int = 1,
                 stream=None, label: str = ''):
        self.total = total
        self.label = label      # a population's 'seed 3: ' (interleaved lines: never rewritten)
        self.done = start
        self.start_done = start
        self.every = max(1, every)
        self.stream = stream or sys.stderr
        self.tty = not label and hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.recent = deque(maxlen=window)
        self.started = time.monotonic()
        self.steps = 0

    def update(self, record) -> str:
        self.done += 1
        self.steps += record.steps
        self.recent.append(record)
        n = len(self.recent)
        rates = outcome_rates((r.outcome, r.success) for r in self.recent)
        success, crash = rates['success_rate'], rates['crash_rate']
        elapsed = time.monotonic() - self.started
        per_episode = elapsed / max(1, self.done - self.start_done)
        left = per_episode * (self.total - self.done)
        line = (f'{self.label}episode {self.done}/{self.total} '
                f'| return {record.episode_return:8.1f} '
                f'| last {n}: success {success:5.1%} crash {crash:5.1%} '
                f'| {self.steps / max(elapsed, 1e-9):6.0f} steps/s | left {left / 60:5.1f} min')
        if self.tty:
            self.stream.write('\r' + line)
            if self.done == self.total:
                self.stream.write('\n')
        elif self.done % self.every == 0 or self.done == self.total:
            self.stream.write(line + '\n')
        self.stream.flush()
        return line
