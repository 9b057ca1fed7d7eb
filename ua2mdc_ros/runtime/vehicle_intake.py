# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer's intake, ROS-free: every vehicle's transitions, checked, counted and queued.

`VehicleIntake.receive` runs on the ROS thread as each message arrives: it decodes and checks a
transition, counts it for its vehicle (received, refused, lost by its seq), and queues it for
the learner (`queue`); a vehicle not yet vetted has its transitions held back until it is
(a start event declaring the trainer's sizes and bounds, or a first episode within them), and a
vehicle the trainer cannot learn from is refused as a whole: what it had stored is taken back
from the replay memory (`take_forgotten`: the store indices the learner forgets). Episode
events count for the outcome rates. `take` hands what is queued to the learner, in order, and
`note_learned` counts, per vehicle, what the learner is done with: what a paced vehicle waits
for.
"""

from collections import deque
import time
from typing import Dict, List, NamedTuple, Optional, Sequence

import numpy as np
from policies.limits import DEFAULT_MAX_VALUE_ABS, same_vehicle, within_bounds
from policies.transition import Transition
from ua2mdc_ros.logs.training_log import outcome_rates
from ua2mdc_ros.runtime.vehicle_stats import VehicleStats
from ua2mdc_ros.wire.interface import decode_transition


class VehicleRefused(ValueError):
    """A vehicle the trainer cannot learn from; `first` is True for the refusal itself."""

    def __init__(self, message: str, first: bool):
        super().__init__(message)
        self.first = first


LEAVE_AFTER_S = 10.0   # a refused vehicle silent this long has left: its refusal ends
# an undeclared vehicle is vetted by a first episode within the trainer's bounds, or by this
# many transitions within them if its first episode is longer (the lander's episodes end at
# 1000 steps): what it sent before is held back, and stored only once it is vetted
MAX_HELD = 1000


class LearnerShape(NamedTuple):
    """The sizes and bounds a trainer learns (an agent's attributes of these names)."""

    obs_dim: int
    action_dim: int
    action_low: Sequence[float]
    action_high: Sequence[float]

    @classmethod
    def of(cls, agent) -> 'LearnerShape':
        return cls(agent.obs_dim, agent.action_dim, [float(v) for v in agent.action_low],
                   [float(v) for v in agent.action_high])


class VehicleIntake:
    """What arrives from the vehicles, before the learner stores it."""

    def __init__(self, shape: LearnerShape, vehicles=('/lander',), window: int = 100,
                 max_observation_abs: float = DEFAULT_MAX_VALUE_ABS,
                 max_reward_abs: float = DEFAULT_MAX_VALUE_ABS,
                 memory_size: Optional[int] = None):
        self.shape = shape              # sizes and bounds only: the intake never learns
        # the replay memory's capacity: what was stored longer ago is overwritten already, so
        # a refusal has nothing of it left to take back (None: remember every store index)
        self.memory_size = memory_size
        self.to_forget: List[int] = []   # store indices of refused vehicles: take_forgotten
        # poison limits: a value beyond these never reaches the replay memory
        self.max_observation_abs = float(max_observation_abs)
        self.max_reward_abs = float(max_reward_abs)
        self.vehicles: Dict[str, VehicleStats] = {v: VehicleStats(v, window) for v in vehicles}
        self.queue = deque()            # (vehicle, Transition), received, not yet handed over
        self.handed = 0                 # handed to the learner, in order: its store index
        self.recent_episodes = deque(maxlen=window)
        self.rejected_seen = 0

    def take(self) -> List[Transition]:
        """Return what is queued, in order, for the learner to store (counted stored)."""
        taken = []
        while self.queue:
            stats, transition = self.queue.popleft()
            stats.stored += 1
            stats.pending.append(self.handed)
            runs = stats.stored_runs
            if runs and runs[-1][1] == self.handed:
                runs[-1][1] += 1
            else:
                runs.append([self.handed, self.handed + 1])
            self.handed += 1
            taken.append(transition)
        if self.memory_size is not None:
            for stats in self.vehicles.values():   # overwritten in the memory by now
                while stats.stored_runs and \
                        stats.stored_runs[0][1] <= self.handed - self.memory_size:
                    stats.stored_runs.popleft()
        return taken

    def take_forgotten(self) -> List[int]:
        """Return the store indices the learner must forget (of vehicles refused since)."""
        forgotten, self.to_forget = self.to_forget, []
        return forgotten

    def note_learned(self, learned: int) -> None:
        """Count as learned, per vehicle, the first `learned` transitions handed over."""
        for stats in self.vehicles.values():
            while stats.pending and stats.pending[0] < learned:
                stats.pending.popleft()
                stats.learned += 1

    def stats(self) -> Dict[str, float]:
        """Return the intake's statistics of /ua2mdc/training; each vehicle's as '<v>/<name>'."""
        overall = {**outcome_rates(self.recent_episodes), 'rejected_transitions': self.rejected,
                   'lost_transitions': sum(v.lost for v in self.vehicles.values())}
        for name, vehicle in self.vehicles.items():
            overall.update({f'{name}/{k}': v for k, v in vehicle.stats().items()})
        return overall

    def health(self) -> tuple:
        """-> (level, message): WARN when transitions were refused since the last look."""
        rejected, self.rejected_seen = self.rejected_seen, self.rejected
        if self.rejected > rejected:
            return 'WARN', f'{self.rejected} transitions refused so far'
        return 'OK', f'{self.handed} transitions taken'

    def vehicle(self, name: str) -> VehicleStats:
        if name not in self.vehicles:
            self.vehicles[name] = VehicleStats(name, self.recent_episodes.maxlen)
        return self.vehicles[name]

    def receive(self, vehicle: str, layout, data) -> None:
        """
        Receive a transition message from `vehicle`.

        Decoded, checked, counted and queued for the learner. A refusal is counted and raised
        (VehicleRefused when the vehicle cannot be learned from, ValueError otherwise).
        """
        stats = self.vehicle(vehicle)
        stats.received += 1
        stats.last_heard = time.monotonic()
        try:
            if stats.refusal:
                raise VehicleRefused(stats.refusal, first=False)
            decoded = decode_transition(layout, data)
            stats.note_sequence(decoded.seq)
            transition = self.check_transition(stats, *decoded[:6])
        except ValueError:
            stats.refused += 1
            raise
        if stats.vetted:
            self.queue.append((stats, transition))
            return
        stats.held.append(transition)
        if transition.terminated or transition.truncated or len(stats.held) >= MAX_HELD:
            self.vet(stats)     # a whole episode (or MAX_HELD steps) within our bounds

    def vet(self, stats: VehicleStats) -> None:
        """Take a vehicle in: what it sent while unvetted goes to the learner."""
        stats.vetted = True
        while stats.held:
            self.queue.append((stats, stats.held.popleft()))

    def refuse_vehicle(self, stats: VehicleStats, message: str) -> None:
        """Refuse a vehicle as a whole: nothing it held back is stored (counted refused)."""
        first = stats.refusal is None
        stats.refusal = message
        stats.refused += len(stats.held)
        stats.held.clear()
        # what it had stored (vetted by an earlier episode) is taken back, and what is still
        # queued for the learner never goes (issue 44.6)
        queued = [t for t in self.queue if t[0] is not stats]
        stats.refused += len(self.queue) - len(queued)
        self.queue = deque(queued)
        taken_back = 0
        for start, end in stats.stored_runs:
            self.to_forget.extend(range(start, end))
            taken_back += end - start
        stats.forgotten += taken_back
        stats.stored_runs.clear()
        stats.vetted = stats.declared = False
        if taken_back:
            message += f' ({taken_back} transitions it had stored are taken back)'
        raise VehicleRefused(message, first)

    def refuse_misfit(self, stats: VehicleStats, message: str) -> None:
        """Refuse a misfit transition: alone if its vehicle declared ours, else the vehicle."""
        if stats.declared:
            raise ValueError(message)
        self.refuse_vehicle(stats, message + ': the vehicle is refused')

    def notice_departures(self, now: float) -> None:
        """End the refusal of a vehicle silent for LEAVE_AFTER_S: it has left."""
        for stats in self.vehicles.values():
            if stats.refusal and stats.last_heard is not None and \
                    now - stats.last_heard > LEAVE_AFTER_S:
                stats.refusal = None

    def refuse(self, vehicle: str) -> None:
        """Count a message refused unread (too large to decode)."""
        stats = self.vehicle(vehicle)
        stats.received += 1
        stats.refused += 1

    def trainer_shape(self) -> str:
        shape = self.shape
        return (f'this trainer learns {shape.obs_dim} observations and {shape.action_dim} '
                f'actions within {shape.action_low}..{shape.action_high}')

    def fits(self, obs_size: int, action_low, action_high=None) -> bool:
        """Whether sizes (and bounds, if given) are this trainer's."""
        shape = self.shape
        if action_high is None:
            return obs_size == shape.obs_dim and len(action_low) == shape.action_dim
        return same_vehicle(obs_size, action_low, action_high, shape.obs_dim, shape.action_low,
                            shape.action_high)

    def check_sizes(self, stats: VehicleStats, obs_size: int, action_low, action_high=None):
        """Refuse the vehicle (VehicleRefused) unless its sizes (and bounds, if given) are ours."""
        if self.fits(obs_size, action_low, action_high):
            return
        bounds = '' if action_high is None else \
            f' within {list(action_low)}..{list(action_high)}'
        self.refuse_vehicle(stats, f'{stats.name} declares {obs_size} observations and '
                            f'{len(action_low)} actions{bounds}; {self.trainer_shape()}: the '
                            'vehicle is refused (start a trainer with its sizes and bounds)')

    def check_transition(self, stats: VehicleStats, obs, action, reward, next_obs,
                         terminated, truncated) -> Transition:
        """
        Check a transition against the trainer's sizes, bounds and poison limits.

        From an undeclared vehicle, a size or an action beyond the trainer's bounds refuses the
        vehicle (VehicleRefused): it flies something this trainer cannot learn. From a vehicle
        that declared our sizes and bounds, such a transition is refused alone (a bug, or
        another participant publishing on its topic), as is a poisoned value.
        """
        action = np.asarray(action, dtype=np.float64)
        shape = self.shape
        if np.size(obs) != shape.obs_dim or action.size != shape.action_dim:
            self.refuse_misfit(stats, f'{stats.name} sends {np.size(obs)} observations and '
                               f'{action.size} actions; {self.trainer_shape()}')
        if not within_bounds(action, shape.action_low, shape.action_high):
            # the replay memory would clamp it: not what the vehicle did
            self.refuse_misfit(stats, f'{stats.name} sent action {action.tolist()}, outside '
                               f"the trainer's bounds ({self.trainer_shape()})")
        for name, values in (('obs', obs), ('next_obs', next_obs)):
            if np.any(np.abs(np.asarray(values, dtype=np.float64)) > self.max_observation_abs):
                raise ValueError(f'{name} beyond +-{self.max_observation_abs:g} '
                                 '(max_observation_abs)')
        if not abs(float(reward)) <= self.max_reward_abs:
            raise ValueError(f'reward {reward} beyond +-{self.max_reward_abs:g} '
                             '(max_reward_abs)')
        return Transition(obs, action, reward, next_obs, terminated, truncated)

    def record_episode(self, vehicle: str, event: dict) -> None:
        """
        Record an episode event.

        An end counts for the outcome rates; a start that declares the vehicle's sizes is checked
        against ours (VehicleRefused).
        """
        stats = self.vehicle(vehicle)
        stats.last_heard = time.monotonic()
        if stats.refusal:
            raise VehicleRefused(stats.refusal, first=False)
        if 'validation' in event:   # no training episode: ua2mdc_ros.runtime.validation_flights
            return
        if event.get('event') == 'start' and 'observation_size' in event:
            # parse_episode_event has checked the fields' types and ranges
            if stats.vetted and not self.fits(event['observation_size'],
                                              event.get('action_low', []),
                                              event.get('action_high')):
                # a vehicle that has shown our sizes (declared them, or flew an episode
                # within them) does not change them mid-run: this start is another
                # participant's on its topic, refused alone, not the vehicle (issue 44.4)
                raise ValueError(f'a start event declaring {event["observation_size"]} '
                                 'observations and other actions or bounds contradicts what '
                                 f'{stats.name} has shown: the event is refused, the vehicle '
                                 'kept')
            self.check_sizes(stats, event['observation_size'], event.get('action_low', []),
                             event.get('action_high'))
            if event.get('action_high') is not None:   # sizes and bounds: nothing to learn
                stats.declared = True                   # of them from its actions
                self.vet(stats)
            return
        if event.get('event') == 'end':
            stats.note_episode_end(event.get('episode'))
            outcome = (event.get('outcome'), event.get('success') is True)
            stats.recent_episodes.append(outcome)
            self.recent_episodes.append(outcome)

    @property
    def rejected(self) -> int:
        """Transitions refused, all vehicles together."""
        return sum(v.refused for v in self.vehicles.values())
