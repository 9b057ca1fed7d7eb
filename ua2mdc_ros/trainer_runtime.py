# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer node's logic, ROS-free: learning, health, signing and persistence.

Two sides, so that no transition is ever dropped because the learner is busy:
- the intake (the ROS thread, as each message arrives; ua2mdc_ros.vehicle_intake) decodes and
  checks a transition, counts it for its vehicle and queues it;
- `learn_step()` (the learner thread, in a loop) stores what is queued, owing
  `updates_per_transition` updates for each, and pays one owed update.
Owed updates beyond `max_updates_owed` (vehicles faster than the learner) are forgone and
counted, never silently skipped. Everything that touches the agent holds `lock`. The weights
it ships are signed (`export_weights`); `save`, `checkpoint` and `resume` keep its state in
its checkpoint_dir (ua2mdc_ros.trainer_files).
"""

from collections import deque
import math
from pathlib import Path
import threading
import time
from typing import Dict, Optional

from policies.agent import OffPolicyAgent
from policies.checkpoint import checkpoint_dict, POLICY_NETWORKS, to_bytes
from policies.limits import DEFAULT_MAX_VALUE_ABS
from ua2mdc_ros.trainer_files import TrainerFiles
from ua2mdc_ros.training_log import outcome_rates
from ua2mdc_ros.vehicle_intake import VehicleIntake, VehicleStats
from ua2mdc_ros.weights_auth import sign_weights, WeightsVersion


class TrainerRuntime:
    def __init__(self, agent: OffPolicyAgent, updates_per_transition: float = 1.0,
                 checkpoint_dir: Optional[Path] = None, window: int = 100,
                 max_observation_abs: float = DEFAULT_MAX_VALUE_ABS,
                 max_reward_abs: float = DEFAULT_MAX_VALUE_ABS,
                 vehicles=('/lander',), max_updates_owed: float = 10_000.0):
        if updates_per_transition < 0:
            raise ValueError('updates_per_transition must be >= 0')
        self.agent = agent
        self.lock = threading.Lock()    # the agent: storing, updating, exporting, saving
        self.arrivals = VehicleIntake(agent, vehicles, window, max_observation_abs,
                                      max_reward_abs)
        # the intake's own objects, read by the learner and the statistics
        self.vehicles, self.intake = self.arrivals.vehicles, self.arrivals.queue
        self.recent_episodes = self.arrivals.recent_episodes
        self.updates_per_transition = updates_per_transition
        self.max_updates_owed = float(max_updates_owed)
        self.files = TrainerFiles(checkpoint_dir)
        self.transitions = 0        # all stored, over resumes
        self.stored_here = 0        # stored by this process: the global index for pacing
        self.owed = 0.0
        self.updates_forgone = 0.0  # owed beyond max_updates_owed: counted, not paid
        self.weights_version = 0
        # the run, for the weights' versions: set at a fresh start, kept by resume.pt, so a
        # policy that follows this run follows it over the trainer's restarts (and a fresh
        # trainer is another run, which such a policy refuses)
        self.run = time.time_ns()
        self.alarms_seen = (0, 0.0)
        self.checkpoint_failures = 0
        self.last_metrics: Dict[str, float] = {}
        self.update_times = deque(maxlen=200)

    # -- the receiving side (ROS thread): ua2mdc_ros.vehicle_intake --------------------------
    def receive(self, vehicle: str, layout, data) -> None:
        """Receive a transition message from `vehicle` (VehicleIntake.receive)."""
        self.arrivals.receive(vehicle, layout, data)

    def refuse(self, vehicle: str) -> None:
        """Count a message refused unread (too large to decode)."""
        self.arrivals.refuse(vehicle)

    def record_episode(self, vehicle: str, event: dict) -> None:
        """Record an episode event (VehicleIntake.record_episode)."""
        self.arrivals.record_episode(vehicle, event)

    def vehicle(self, name: str) -> VehicleStats:
        return self.arrivals.vehicle(name)

    def notice_departures(self, now: float) -> None:
        self.arrivals.notice_departures(now)

    @property
    def rejected(self) -> int:
        """Transitions refused, all vehicles together."""
        return self.arrivals.rejected

    # -- the learning side (learner thread) --------------------------------------------------
    def learn_step(self) -> bool:
        """Store everything received, then pay one owed update. -> whether it did anything."""
        with self.lock:
            stored = self.store_received()
            updated = self.run_owed_updates(1) > 0
        return stored or updated

    def store_received(self) -> bool:
        stored = False
        while self.intake:
            stats, transition = self.intake.popleft()
            self.agent.store(transition)
            stats.stored += 1
            stats.pending.append(self.stored_here)
            self.stored_here += 1
            self.transitions += 1
            stored = True
            if self.agent.ready_to_update():
                self.owed += self.updates_per_transition
        if self.owed > self.max_updates_owed:
            self.updates_forgone += self.owed - self.max_updates_owed
            self.owed = self.max_updates_owed
        self.mark_learned()
        return stored

    def run_owed_updates(self, max_updates: int) -> int:
        done = 0
        while self.owed >= 1.0 and done < max_updates:
            metrics = self.agent.train_step()
            if metrics is None:
                break
            self.last_metrics = metrics
            self.owed -= 1.0
            done += 1
            self.update_times.append(time.monotonic())
        if done:
            self.mark_learned()
        return done

    def mark_learned(self) -> None:
        learned_here = self.stored_here - math.ceil(self.owed)
        for stats in self.vehicles.values():
            while stats.pending and stats.pending[0] < learned_here:
                stats.pending.popleft()
                stats.learned += 1

    @property
    def learned(self) -> int:
        """Transitions stored by this process whose owed updates are all paid."""
        return max(self.stored_here - math.ceil(self.owed), 0)

    # -- reporting ---------------------------------------------------------------------------
    def health(self) -> tuple:
        """
        -> (level, message) for /diagnostics.

        ERROR when the last update's losses are not finite, WARN while transitions are being
        refused or updates forgone.
        """
        bad = [k for k, v in self.last_metrics.items() if not math.isfinite(v)]
        if bad:
            return 'ERROR', f'non-finite {", ".join(bad)} in the last update'
        alarms, self.alarms_seen = self.alarms_seen, (self.rejected, self.updates_forgone)
        if self.updates_forgone > alarms[1]:
            return 'WARN', (f'{self.updates_forgone:.0f} owed updates forgone: vehicles step '
                            'faster than the learner (pace them: max_unlearned)')
        if self.rejected > alarms[0]:
            return 'WARN', f'{self.rejected} transitions refused so far'
        return 'OK', f'{self.agent.num_updates} updates'

    def stats(self) -> Dict[str, float]:
        """
        Return the statistics of /ua2mdc/training.

        The learner's, then each vehicle's under '<vehicle>/<name>'.
        """
        times = self.update_times
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and \
            times[-1] > times[0] else 0.0
        overall = {
            'transitions': self.transitions, 'buffer_size': len(self.agent.buffer),
            'updates': self.agent.num_updates, 'updates_owed': self.owed,
            'updates_forgone': self.updates_forgone, 'update_rate_hz': rate,
            'weights_version': self.weights_version, **outcome_rates(self.recent_episodes),
            'rejected_transitions': self.rejected, 'queued_transitions': len(self.intake),
            'lost_transitions': sum(v.lost for v in self.vehicles.values()),
            'updates_skipped': self.agent.skipped_updates,
            **{k.replace('/', '_'): v for k, v in self.last_metrics.items()},
        }
        for name, vehicle in self.vehicles.items():
            overall.update({f'{name}/{k}': v for k, v in vehicle.stats().items()})
        return overall

    def export_weights(self, key: bytes):
        """
        Sign and serialise the weights a policy needs.

        The actor and critics (what a policy needs), signed with `key`, under a new version
        (this run, a higher counter) -> (layout, payload) of the weights message. Serialised
        under the lock: the learner never changes weights halfway through a shipment.
        """
        with self.lock:
            self.weights_version = max(self.weights_version + 1, self.agent.num_updates)
            policy = checkpoint_dict(self.agent, {'weights_version': self.weights_version,
                                                  'updates': self.agent.num_updates},
                                     POLICY_NETWORKS)
            return sign_weights(key, WeightsVersion(self.run, self.weights_version),
                                self.agent.num_updates, to_bytes(policy))

    # -- persistence: ua2mdc_ros.trainer_files ---------------------------------------------
    @property
    def checkpoint_dir(self) -> Optional[Path]:
        """Return the folder its files go to (None: it keeps none)."""
        return self.files.folder

    def checkpoint(self, final: bool = False) -> Optional[str]:
        """
        Save, and note the progress (final: a clean stop); -> None, or why it failed.

        A failure (non-finite weights, a full disk or any other I/O error) is counted in
        checkpoint_failures and leaves the last good files as they were; learning goes on.
        """
        try:
            self.save()
            self.write_progress(clean=final)
        except (ValueError, OSError) as error:
            self.checkpoint_failures += 1
            return f'{type(error).__name__}: {error}'[:200]
        return None

    def save(self) -> None:
        """Write latest.pt and resume.pt atomically, under the lock (TrainerFiles.save)."""
        with self.lock:
            self.files.save(self.agent, {'transitions': self.transitions, 'owed': self.owed,
                                         'weights_version': self.weights_version,
                                         'run': self.run})

    def write_progress(self, clean: bool = False) -> None:
        """Note how far learning has come (each second, and at the final save: clean)."""
        self.files.write_progress(self.run, self.agent.num_updates, self.transitions, clean)

    def lost_since_checkpoint(self, resumed: bool) -> Optional[Dict[str, int]]:
        """Return what a killed predecessor learned after its last checkpoint, or None."""
        return self.files.lost_since_checkpoint(
            self.run, (self.agent.num_updates, self.transitions), resumed)

    @staticmethod
    def check_fresh_start(checkpoint_dir: Optional[Path], overwrite: bool) -> None:
        """Refuse a fresh start over a trained run's files unless asked (ValueError)."""
        TrainerFiles(checkpoint_dir).check_fresh_start(overwrite)

    @classmethod
    def resume(cls, checkpoint_dir: Path, updates_per_transition: float, seed: int = 0,
               warn=None, vehicle_sizes=None, **options) -> Optional['TrainerRuntime']:
        """
        Return the runtime saved in checkpoint_dir (TrainerFiles.load), or None if none is.

        vehicle_sizes, when given, must be the saved agent's (ValueError otherwise); options go
        to the constructor.
        """
        saved = TrainerFiles(checkpoint_dir).load(seed, warn, vehicle_sizes)
        if saved is None:
            return None
        agent, counters = saved
        runtime = cls(agent, updates_per_transition, checkpoint_dir, **options)
        runtime.transitions = int(counters['transitions'])
        runtime.owed = float(counters['owed'])
        runtime.weights_version = int(counters['weights_version'])
        runtime.run = int(counters.get('run', runtime.run))   # older files: a new run
        return runtime
