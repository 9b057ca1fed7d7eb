# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Selection through ROS: each candidate flies a vehicle's selection episodes as its policy.

`choose_policy --vehicle /cart a.pt b.pt` (ua2mdc_ros.tools.choose_policy) runs this, for a
vehicle of your own as for the lander's sim_bridge. For each candidate in turn, in this one
process:

1. a policy_node in the vehicle's namespace flies the candidate deployed, as
   `policy_node --ros-args -p checkpoint:=<candidate>` would (its checkpoint's settings);
2. once the vehicle and its policy hear each other, the vehicle is sent a signed request of
   the validation protocol (README "Your own vehicle") for the selection episodes:
   sim_bridge.episode_seeds.validation_episodes(2 N, SELECTION_SEED);
3. the flight is followed and checked as a trainer follows a validation (TrainerValidation:
   the episodes asked, each decision deployed on the candidate's weights) and scored. A void
   flight (a lost request, a vehicle silent for 60 s) is asked once more, then given up.

The candidate's policy is then destroyed and the next one flies. Nothing else may command
the vehicle meanwhile: a policy already on its `command` is refused at the start and at each
flight's end (discovery may show it only then), and a trainer must not be asking it for
validations.
"""

import time
from typing import Callable, List

from diagnostic_msgs.msg import DiagnosticArray
from sim_bridge.episode_seeds import SELECTION_SEED
from std_msgs.msg import Float32MultiArray, String
from ua2mdc_ros.ros.endpoints import WatchedNode
from ua2mdc_ros.ros.node_helpers import (CallbackGuard, diagnostic_array, EVENT_QOS, LogThrottle,
                                         TELEMETRY_QOS)
from ua2mdc_ros.ros.ros_messages import read_decision, read_episode_event
from ua2mdc_ros.runtime.validation_flights import TrainerValidation
from ua2mdc_ros.runtime.validation_rule import Validation
from ua2mdc_ros.wire.interface import InterfaceError

DISCOVERY_TIMEOUT_S = 60.0   # for the vehicle and a candidate's policy to hear each other
FLIGHTS_PER_CANDIDATE = 2    # a void flight is asked once more


class SelectionNode(WatchedNode):
    """Ask a vehicle for selection flights and follow them; the candidate's policy flies."""

    def __init__(self, vehicle: str, key: bytes, run: int):
        super().__init__('choose_policy', use_global_arguments=False)
        self.vehicle = vehicle
        self.follower = TrainerValidation(key, run)
        self.verdict = None            # of the flight in the air: ('scored' | 'void', ...)
        self.candidate = ''
        self.events_refused = self.decisions_refused = 0
        self.guard = CallbackGuard(self.get_logger())
        self.throttle = LogThrottle()
        self.request_pub = self.create_publisher(String, f'{vehicle}/validation', EVENT_QOS)
        self.events_sub = self.create_subscription(
            String, f'{vehicle}/episode', self.guard('episode', self.on_episode), EVENT_QOS,
            raw=True)
        self.decisions_sub = self.create_subscription(
            Float32MultiArray, f'{vehicle}/uncertainty',
            self.guard('uncertainty', self.on_uncertainty), TELEMETRY_QOS, raw=True)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     TELEMETRY_QOS)
        self.create_timer(1.0, self.guard('diagnostics', self.publish_status))

    def vehicle_heard(self) -> bool:
        """Whether a vehicle publishes its episode events in that namespace."""
        return self.count_publishers(f'{self.vehicle}/episode') > 0

    def cannot_validate(self) -> bool:
        """Whether the vehicle's start events say it cannot fly validation episodes."""
        return self.follower.can_validate.get(self.vehicle) is False

    def ask(self, request_id: int, episodes: int, weights_version: int) -> None:
        self.verdict = None
        self.request_pub.publish(String(data=self.follower.ask(
            request_id, self.vehicle, episodes, weights_version, training_episode=0,
            seed=SELECTION_SEED)))

    def on_episode(self, data: bytes) -> None:
        try:
            event = read_episode_event(data)
        except InterfaceError as error:
            self.events_refused += 1
            if self.throttle.due('bad event', 5.0):
                self.get_logger().warn(f'refused an episode event of {self.vehicle}: {error}')
            return
        if event['event'] == 'start' and 'validation' not in event:
            self.follower.note_start(self.vehicle, event)
        verdict = self.follower.on_event(self.vehicle, event)
        if verdict is not None:
            self.verdict = verdict

    def on_uncertainty(self, data: bytes) -> None:
        if self.follower.flight is None:
            return
        try:
            decision = read_decision(data)
        except InterfaceError as error:
            self.decisions_refused += 1
            if self.throttle.due('bad decision', 5.0):
                self.get_logger().warn(f'refused an uncertainty message: {error}')
            return
        self.follower.on_decision(self.vehicle, int(decision['weights_version']),
                                  bool(decision['explore']))

    def settled(self) -> bool:
        """Whether the flight is scored or void, or the vehicle says it cannot fly it."""
        if self.verdict is None:
            self.verdict = self.follower.check()   # void once the vehicle is silent too long
        return self.verdict is not None or self.cannot_validate()

    def publish_status(self) -> None:
        flight = self.follower.flight
        message = (f'{self.candidate}: {len(flight.outcomes)} of {flight.episodes} selection '
                   'episodes flown') if flight is not None else 'between candidates'
        self.diagnostics_pub.publish(diagnostic_array(self, [(
            f'ua2mdc: choose_policy {self.vehicle}', 'OK', message,
            {'events_refused': self.events_refused,
             'decisions_refused': self.decisions_refused,
             **self.follower.status_values()})]))


def fly_selection(vehicle: str, candidates: List[str], episodes_per_scenario: int,
                  key: bytes, weights_key_file: str,
                  say: Callable[[str], None] = None) -> List[Validation]:
    """
    Fly each candidate on the vehicle's selection episodes; -> their scores, in order.

    ValueError, in one line, when the vehicle cannot be reached or cannot fly them. say: where
    progress lines go (None: standard output, each line at once, also into a pipe or a log).
    """
    say = say or (lambda line: print(line, flush=True))
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from ua2mdc_ros.nodes.policy_node import PolicyNode
    from rclpy.signals import SignalHandlerOptions
    # Ctrl-C stays Python's KeyboardInterrupt: choose_policy says in one line that it stopped
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    selection = SelectionNode(vehicle, key, run=time.time_ns())
    executor = SingleThreadedExecutor()
    executor.add_node(selection)

    def spin_until(condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return condition()

    try:
        if not spin_until(selection.vehicle_heard, DISCOVERY_TIMEOUT_S):
            raise ValueError(f'no vehicle at {vehicle} within {DISCOVERY_TIMEOUT_S:.0f} s: '
                             f'nothing publishes {vehicle}/episode (start it first)')
        scores, request_id = [], 0
        for order, path in enumerate(candidates):
            policy = PolicyNode(
                namespace=vehicle, use_global_arguments=False, parameter_overrides=[
                    Parameter('checkpoint', value=path), Parameter('mode', value='deploy'),
                    Parameter('weights_key_file', value=weights_key_file)])
            executor.add_node(policy)
            selection.candidate = path
            try:
                if not spin_until(lambda: policy.command_pub.get_subscription_count() > 0 and
                                  policy.count_publishers(f'{vehicle}/observation') > 0 and
                                  selection.decisions_sub.get_publisher_count() > 0,
                                  DISCOVERY_TIMEOUT_S):
                    raise ValueError(f'the policy of {path} and the vehicle at {vehicle} did '
                                     f'not hear each other within {DISCOVERY_TIMEOUT_S:.0f} s')
                # the graph may not hold every writer yet, so each flight's end checks again;
                # a policy gone lingers in it a while, so later candidates check only then
                if order == 0:
                    refuse_other_commanders(selection)
                scores.append(fly_candidate(selection, spin_until, policy, path,
                                            2 * episodes_per_scenario, request_id, say))
                request_id += FLIGHTS_PER_CANDIDATE
            finally:
                executor.remove_node(policy)
                policy.destroy_node()
        return scores
    finally:
        executor.shutdown(timeout_sec=0)
        selection.destroy_node()
        rclpy.try_shutdown()


def refuse_other_commanders(selection: SelectionNode) -> None:
    """ValueError, in one line, when a policy besides the candidate's commands the vehicle."""
    vehicle = selection.vehicle
    others = selection.count_publishers(f'{vehicle}/command') - 1
    if others > 0:
        raise ValueError(f'another policy commands {vehicle} ({others} more writer'
                         f'{"s" if others > 1 else ""} on {vehicle}/command): stop '
                         'it first, each candidate flies as its policy')


def fly_candidate(selection: SelectionNode, spin_until, policy, path: str, episodes: int,
                  first_id: int, say: Callable[[str], None]) -> Validation:
    """Ask the vehicle to fly one candidate's selection, at most twice; -> its score."""
    vehicle, version = selection.vehicle, policy.runtime.weights_version
    cannot = ValueError(f'the vehicle at {vehicle} cannot fly selection episodes: its start '
                        'events do not say "can_validate": true (README "Your own vehicle")')
    # a vehicle that can fly them reads requests; one that cannot says so at its next start
    if not spin_until(lambda: selection.request_pub.get_subscription_count() > 0 or
                      selection.cannot_validate(), DISCOVERY_TIMEOUT_S):
        raise ValueError(f'the vehicle at {vehicle} reads no requests on {vehicle}/validation '
                         f'and began no episode within {DISCOVERY_TIMEOUT_S:.0f} s')
    for attempt in range(1, FLIGHTS_PER_CANDIDATE + 1):
        if selection.cannot_validate():
            raise cannot
        selection.ask(first_id + attempt, episodes, version)
        say(f'{path}: {episodes} selection episodes asked of {vehicle}')
        began = time.monotonic()
        spin_until(selection.settled, float('inf'))
        if selection.verdict is None:   # its start events say it cannot fly them
            selection.follower.end('void', 'the vehicle cannot fly them')
            raise cannot
        # a flight another policy commanded too is no score, and the likeliest cause of a void
        refuse_other_commanders(selection)
        verdict, flight, what = selection.verdict
        if verdict == 'scored':
            say(f'{path}: flown in {time.monotonic() - began:.0f} s, {what.summary()}')
            return what
        say(f'{path}: selection flight void ({what})' +
            ('; asking again' if attempt < FLIGHTS_PER_CANDIDATE else ''))
    raise ValueError(f'{path}: {FLIGHTS_PER_CANDIDATE} selection flights on {vehicle} void '
                     f'(the last: {what})')
