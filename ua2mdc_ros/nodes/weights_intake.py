# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A following policy's intake of its trainer's weights, off the decision path.

Each message's signed header is checked at once (microseconds: PolicyRuntime.check_header);
its body is verified, parsed and built on a worker thread (prepare_weights), the newest one
waiting behind it; the node installs what is ready between decisions (`install_ready`), never
while a validation flies: a validation flies the weights it began with to its end. Those it
asks for are taken before it begins (`take_under_test`).
"""

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

from std_msgs.msg import UInt8MultiArray
from ua2mdc_ros.ros.node_helpers import read_message, take_waiting
from ua2mdc_ros.ros.ros_messages import bytes_from_uint8_multiarray
from ua2mdc_ros.runtime.weights_rule import WeightsRefused
from ua2mdc_ros.wire.interface import InterfaceError

# messages taken per callback beyond the first: a flood delays a decision by at most about
# this many header checks (~20 us each)
WEIGHTS_DRAIN = 256
WEIGHTS_UNDER_TEST_WAIT_S = 5.0     # for the weights a validation asks (verified: milliseconds)


class WeightsIntake:
    def __init__(self, runtime, logger, throttle, note_refused: Callable[[int], None]):
        self.runtime, self.logger, self.throttle = runtime, logger, throttle
        self.note_refused = note_refused    # bytes of a message refused unread (memory given back)
        self.worker = ThreadPoolExecutor(max_workers=1)
        self.job = None                     # the message being prepared
        self.waiting = None                 # the newest one behind it
        self.superseded = 0                 # messages a newer one replaced before they were read

    def take(self, data: bytes) -> None:
        """Check the signed header at once; hand the rest to the worker, newest waiting."""
        try:
            try:
                message = bytes_from_uint8_multiarray(
                    read_message(data, UInt8MultiArray, self.runtime.max_weights_bytes))
            except InterfaceError as error:
                self.note_refused(len(data))
                raise self.runtime.refuse_unreadable(len(data), str(error)) from None
            header = self.runtime.check_header(*message)
        except WeightsRefused as error:
            # a trainer's first shipment is untrained: expected at the start of training
            if self.throttle.due(f'weights refused {error.reason == "untrained"}', 5.0):
                text = f'weights refused ({self.runtime.weights_refused} so far): {error}'
                if error.reason == 'untrained':
                    self.logger.info(text)
                else:
                    self.logger.warn(text)
            return
        if self.job is None:
            self.job = self.worker.submit(self.runtime.prepare_weights, header, *message)
        else:
            if self.waiting is not None:
                self.superseded += 1
            self.waiting = (header, *message)

    def take_queued(self, subscription) -> None:
        """Take every message waiting in the reader's queue (take_waiting)."""
        for waiting in take_waiting(subscription, WEIGHTS_DRAIN):
            self.take(waiting)

    def install_ready(self) -> None:
        """Fly the prepared weights, if any are ready and no validation flies."""
        job = self.job
        if job is None or not job.done() or self.runtime.validating is not None:
            return
        self.job = None
        if self.waiting is not None:
            self.job = self.worker.submit(self.runtime.prepare_weights, *self.waiting)
            self.waiting = None
        try:
            version = self.runtime.install(job.result())
        except WeightsRefused as error:
            self.logger.warn(f'weights refused ({self.runtime.weights_refused} so far): '
                             f'{error}', throttle_duration_sec=5.0)
            return
        self.logger.info(f'adopted weights version {version} of trainer run '
                         f'{self.runtime.trainer_run}', throttle_duration_sec=5.0)

    def take_under_test(self, subscription, version: int) -> None:
        """
        Install the weights of `version`, which a validation about to begin asks for.

        The trainer asks once they are delivered (acknowledged), but the executor may serve the
        vehicle's start event before the weights' callback: they are taken from the queue here,
        and the worker is waited for. A validation that finds them nowhere flies the weights
        it has, which the trainer will not score.
        """
        if self.runtime.validating is not None:
            return
        self.take_queued(subscription)
        while self.job is not None and self.runtime.weights_version != version:
            try:
                self.job.result(timeout=WEIGHTS_UNDER_TEST_WAIT_S)
            except TimeoutError:
                return
            except WeightsRefused:
                pass   # counted, and said, by install_ready
            self.install_ready()

    def shutdown(self) -> None:
        self.worker.shutdown(wait=False, cancel_futures=True)
