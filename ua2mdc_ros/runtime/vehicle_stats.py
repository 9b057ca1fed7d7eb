# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What the trainer knows of each vehicle: its counts, its vetting and its episodes.

One VehicleStats per vehicle namespace, kept by the intake (ua2mdc_ros.runtime.vehicle_intake)
and reported per vehicle on /ua2mdc/training and /diagnostics.
"""

from collections import deque
from typing import Dict, Optional

from ua2mdc_ros.logs.training_log import outcome_rates
from ua2mdc_ros.wire.interface import SEQUENCE_MODULUS


class VehicleStats:
    """
    What the trainer knows of one vehicle (one namespace), counted from this process's start.

    Every transition that arrived is received, then either refused or stored; gaps in its seq are
    lost; stored ones become learned once their owed updates are paid. The first seq heard from a
    run of the vehicle counts what it sent before this trainer heard it (`unheard`): sent before
    the trainer started, or before the two had discovered each other. Episode ends are
    numbered too: a number skipped between two heard is an episode event lost
    (`episodes_missed`), so its outcome is missing from the rates.
    """

    def __init__(self, name: str, window: int = 100):
        self.name = name
        # a vehicle's transitions are held back until it is vetted: by a start event declaring
        # the trainer's sizes and bounds, or (undeclared) by a first episode whose every action
        # lay within the trainer's bounds; a vehicle refused meanwhile has nothing stored
        self.vetted = False
        self.declared = False       # its start event declared our sizes and bounds
        self.held = deque()
        self.refusal: Optional[str] = None     # refused as a whole, until it leaves
        self.last_heard: Optional[float] = None
        self.received = 0
        self.refused = 0
        self.stored = 0
        self.learned = 0
        self.lost = 0
        self.unheard = 0
        self.restarts = 0           # its seq started again: the vehicle restarted
        self.unsequenced = 0        # transitions without seq: losses not countable
        self.events_refused = 0     # episode events that were malformed or declared other sizes
        self.episodes_missed = 0
        self.last_episode: Optional[int] = None
        self.next_seq: Optional[int] = None
        self.pending = deque()      # global store index of each stored, not yet learned
        # [start, end) runs of the store indices of what it had stored: what a refusal takes
        # back (forgotten) from the replay memory
        self.stored_runs = deque()
        self.forgotten = 0
        self.recent_episodes = deque(maxlen=window)
        self.alarms_seen = (0, 0, 0)    # (lost, refused, episodes missed) at the last look

    def note_sequence(self, seq: Optional[int]) -> None:
        if seq is None:
            self.unsequenced += 1
            return
        if self.next_seq is None:
            self.unheard += seq     # the first we hear of the vehicle
        else:
            gap = (seq - self.next_seq) % SEQUENCE_MODULUS
            if gap >= SEQUENCE_MODULUS // 2:
                self.restarts += 1  # seq went back: a new run of the vehicle, nothing lost
                self.unheard += seq     # ... but what it sent before we heard it
            else:
                self.lost += gap
        self.next_seq = (seq + 1) % SEQUENCE_MODULUS

    def note_episode_end(self, episode) -> None:
        if not isinstance(episode, int) or isinstance(episode, bool):
            return                  # unnumbered: nothing to check
        if self.last_episode is not None and episode > self.last_episode:
            self.episodes_missed += episode - self.last_episode - 1
        self.last_episode = episode  # a number that went back: the vehicle started again

    @property
    def handled(self) -> int:
        """
        Return what a paced vehicle waits for (<vehicle>/learned).

        Its transitions the trainer is done with, learned from or refused (a refused one has
        nothing left to wait for), and those held until the vehicle is vetted (so a paced,
        undeclared vehicle can fly the episode that vets it).
        """
        return self.learned + self.refused + len(self.held)

    def stats(self) -> Dict[str, float]:
        return {'received': self.received, 'stored': self.stored, 'refused': self.refused,
                'forgotten': self.forgotten,
                'lost': self.lost, 'unheard': self.unheard, 'learned': self.learned,
                'restarts': self.restarts,
                'events_refused': self.events_refused, 'episodes_missed': self.episodes_missed,
                **outcome_rates(self.recent_episodes)}

    def health(self) -> tuple:
        """
        -> (level, message).

        ERROR while its sizes do not match, WARN when transitions were lost or refused since the
        last look.
        """
        if self.refusal:
            return 'ERROR', self.refusal
        alarms = self.alarms_seen
        self.alarms_seen = (self.lost, self.refused, self.episodes_missed)
        if self.lost > alarms[0]:
            return 'WARN', f'{self.lost} transitions lost (gaps in seq) so far'
        if self.refused > alarms[1]:
            return 'WARN', f'{self.refused} transitions refused so far'
        if self.episodes_missed > alarms[2]:
            return 'WARN', f'{self.episodes_missed} episode events missed so far'
        unheard = f', {self.unheard} sent before it heard the vehicle' if self.unheard else ''
        if self.stored and not self.declared:
            # vetted by its actions alone: a vehicle whose own bounds are narrower than the
            # trainer's would fly commands it then clamps, and nothing here could tell
            return 'WARN', (f'{self.stored} transitions stored from a vehicle that declared '
                            'no sizes and bounds (vetted by its actions only): have its start '
                            'events declare observation_size, action_low and action_high')
        return 'OK', f'{self.stored} transitions stored, none lost{unheard}'
