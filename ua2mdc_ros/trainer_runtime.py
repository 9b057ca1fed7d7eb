# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer node's logic, ROS-free.

Take every vehicle's transitions, owe updates, ship weights, resume.

Two sides, so that no transition is ever dropped because the learner is busy:
- `receive(vehicle, layout, data)` (the ROS thread, as each message arrives) decodes and checks
  a transition, counts it for its vehicle (received, refused, lost by its seq) and queues it;
- `learn_step()` (the learner thread, in a loop) stores what is queued, owing
  `updates_per_transition` updates for each, and pays one owed update.
Owed updates beyond `max_updates_owed` (vehicles faster than the learner) are forgone and
counted, never silently skipped. Everything that touches the agent holds `lock`.
"""

from collections import deque
import math
from pathlib import Path
import threading
import time
from typing import Dict, Optional

import numpy as np
from policies.agent import OffPolicyAgent
from policies.buffer import Transition
from policies.checkpoint import (checkpoint_dict, load_resume_state, previous_path,
                                 save_checkpoint, save_resume_state, to_bytes, weights_digest)
from ua2mdc_ros.interface import decode_transition, SEQUENCE_MODULUS
from ua2mdc_ros.weights_auth import sign_weights, WeightsVersion


class SizeMismatch(ValueError):
    """A vehicle whose sizes are not the trainer's; `first` is True for its first refusal."""

    def __init__(self, message: str, first: bool):
        super().__init__(message)
        self.first = first


def outcome_rates(episodes) -> Dict[str, float]:
    """Episodes [(outcome, success)] -> their count, success rate and crash rate."""
    n = len(episodes)
    return {'episodes_recent': n,
            'success_rate': sum(s for _, s in episodes) / n if n else 0.0,
            'crash_rate': sum(o == 'crashed' for o, _ in episodes) / n if n else 0.0}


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
        self.recent_episodes = deque(maxlen=window)
        self.size_error: Optional[str] = None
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
        nothing left to wait for).
        """
        return self.learned + self.refused

    def stats(self) -> Dict[str, float]:
        return {'received': self.received, 'stored': self.stored, 'refused': self.refused,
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
        if self.size_error:
            return 'ERROR', self.size_error
        alarms = self.alarms_seen
        self.alarms_seen = (self.lost, self.refused, self.episodes_missed)
        if self.lost > alarms[0]:
            return 'WARN', f'{self.lost} transitions lost (gaps in seq) so far'
        if self.refused > alarms[1]:
            return 'WARN', f'{self.refused} transitions refused so far'
        if self.episodes_missed > alarms[2]:
            return 'WARN', f'{self.episodes_missed} episode events missed so far'
        unheard = f', {self.unheard} sent before it heard the vehicle' if self.unheard else ''
        return 'OK', f'{self.stored} transitions stored, none lost{unheard}'


class TrainerRuntime:
    def __init__(self, agent: OffPolicyAgent, updates_per_transition: float = 1.0,
                 checkpoint_dir: Optional[Path] = None, window: int = 100,
                 max_observation_abs: float = 1e4, max_reward_abs: float = 1e4,
                 vehicles=('/lander',), max_updates_owed: float = 10_000.0):
        if updates_per_transition < 0:
            raise ValueError('updates_per_transition must be >= 0')
        self.agent = agent
        self.lock = threading.Lock()    # the agent: storing, updating, exporting, saving
        # poison limits: a value beyond these never reaches the replay memory
        self.max_observation_abs = float(max_observation_abs)
        self.max_reward_abs = float(max_reward_abs)
        self.updates_per_transition = updates_per_transition
        self.max_updates_owed = float(max_updates_owed)
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else None
        self.transitions = 0        # all stored, over resumes
        self.stored_here = 0        # stored by this process: the global index for pacing
        self.owed = 0.0
        self.updates_forgone = 0.0  # owed beyond max_updates_owed: counted, not paid
        self.weights_version = 0
        # this process's run, for the weights' versions: a restarted trainer is a later run,
        # so its weights are newer than anything the last run sent, whatever the counter
        self.run = time.time_ns()
        self.alarms_seen = (0, 0.0)
        self.vehicles: Dict[str, VehicleStats] = {v: VehicleStats(v, window) for v in vehicles}
        self.intake = deque()       # (vehicle, Transition), received, not yet stored
        self.last_metrics: Dict[str, float] = {}
        self.recent_episodes = deque(maxlen=window)
        self.update_times = deque(maxlen=200)

    def vehicle(self, name: str) -> VehicleStats:
        if name not in self.vehicles:
            self.vehicles[name] = VehicleStats(name, self.recent_episodes.maxlen)
        return self.vehicles[name]

    # -- the receiving side (ROS thread) -----------------------------------------------------
    def receive(self, vehicle: str, layout, data) -> None:
        """
        Receive a transition message from `vehicle`.

        Decoded, checked, counted and queued for the learner. A refusal is counted and raised
        (SizeMismatch when the vehicle's sizes are not the trainer's, ValueError otherwise).
        """
        stats = self.vehicle(vehicle)
        stats.received += 1
        try:
            decoded = decode_transition(layout, data)
            stats.note_sequence(decoded.seq)
            transition = self.check_transition(stats, *decoded[:6])
        except ValueError:
            stats.refused += 1
            raise
        stats.size_error = None
        self.intake.append((stats, transition))

    def refuse(self, vehicle: str) -> None:
        """Count a message refused unread (too large to decode)."""
        stats = self.vehicle(vehicle)
        stats.received += 1
        stats.refused += 1

    def check_sizes(self, stats: VehicleStats, obs_size: int, action_low, action_high=None):
        """Raise SizeMismatch unless the vehicle's sizes (and bounds, when given) are ours."""
        agent = self.agent
        fits = obs_size == agent.obs_dim and len(action_low) == agent.action_dim
        if fits and action_high is not None:
            fits = np.allclose(action_low, agent.action_low) and \
                np.allclose(action_high, agent.action_high)
        if fits:
            return
        bounds = '' if action_high is None else \
            f' within {list(action_low)}..{list(action_high)}'
        message = (f'{stats.name} sends {obs_size} observations and {len(action_low)} '
                   f'actions{bounds}; this trainer learns {agent.obs_dim} and '
                   f'{agent.action_dim} within {agent.action_low}..{agent.action_high}: '
                   'its transitions are refused (start a trainer with its sizes)')
        first = stats.size_error is None
        stats.size_error = message
        raise SizeMismatch(message, first)

    def check_transition(self, stats: VehicleStats, obs, action, reward, next_obs,
                         terminated, truncated) -> Transition:
        """Check a transition against the vehicle's sizes and the poison limits."""
        action = np.asarray(action, dtype=np.float64)
        self.check_sizes(stats, np.size(obs), action)
        for name, values in (('obs', obs), ('next_obs', next_obs)):
            if np.any(np.abs(np.asarray(values, dtype=np.float64)) > self.max_observation_abs):
                raise ValueError(f'{name} beyond +-{self.max_observation_abs:g} '
                                 '(max_observation_abs)')
        low, high = np.asarray(self.agent.action_low), np.asarray(self.agent.action_high)
        slack = 1e-6 * (high - low)
        if not np.all((action >= low - slack) & (action <= high + slack)):
            # the replay memory would clamp it silently: not what the vehicle did
            raise ValueError(f"action {action.tolist()} outside the vehicle's bounds")
        if not abs(float(reward)) <= self.max_reward_abs:
            raise ValueError(f'reward {reward} beyond +-{self.max_reward_abs:g} '
                             '(max_reward_abs)')
        return Transition(obs, action, reward, next_obs, terminated, truncated)

    def record_episode(self, vehicle: str, event: dict) -> None:
        """
        Record an episode event.

        An end counts for the outcome rates; a start that declares the vehicle's sizes is checked
        against ours (SizeMismatch).
        """
        stats = self.vehicle(vehicle)
        if event.get('event') == 'start' and 'observation_size' in event:
            try:
                self.check_sizes(stats, int(event['observation_size']),
                                 list(event.get('action_low', [])),
                                 list(event.get('action_high', [])))
            except (TypeError, ValueError) as error:
                if isinstance(error, SizeMismatch):
                    raise
                raise ValueError(f'bad size declaration: {error}') from None
            return
        if event.get('event') == 'end':
            stats.note_episode_end(event.get('episode'))
            outcome = (event.get('outcome'), event.get('success') is True)
            stats.recent_episodes.append(outcome)
            self.recent_episodes.append(outcome)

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
    def rejected(self) -> int:
        """Transitions refused, all vehicles together."""
        return sum(v.refused for v in self.vehicles.values())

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
            full = checkpoint_dict(self.agent, {'weights_version': self.weights_version,
                                                'updates': self.agent.num_updates})
            full['weights'] = {k: v for k, v in full['weights'].items()
                               if k in ('actor', 'critic')}
            full['digest'] = weights_digest(full['weights'])
            return sign_weights(key, WeightsVersion(self.run, self.weights_version),
                                self.agent.num_updates, to_bytes(full))

    # -- persistence -------------------------------------------------------------------------
    def save(self) -> None:
        """
        Latest.pt (a policy checkpoint) and resume.pt (all training state), atomically.

        Raises ValueError, writing nothing, when the weights are not finite: the files of the last
        good save stay (and resume.pt keeps its predecessor, resume.prev.pt).
        """
        if self.checkpoint_dir is None:
            return
        with self.lock:
            meta = {'weights_version': self.weights_version, 'updates': self.agent.num_updates}
            save_checkpoint(self.checkpoint_dir / 'latest.pt', self.agent, meta)
            save_resume_state(self.checkpoint_dir / 'resume.pt', self.agent, {
                'trainer': {'transitions': self.transitions, 'owed': self.owed,
                            'weights_version': self.weights_version}}, meta)

    @staticmethod
    def check_fresh_start(checkpoint_dir: Optional[Path], overwrite: bool) -> None:
        """Refuse a fresh start over a trained run's files unless asked (ValueError)."""
        if checkpoint_dir is None or overwrite:
            return
        folder = Path(checkpoint_dir)
        resume = folder / 'resume.pt'
        found = [p.name for p in (folder / 'latest.pt', resume, previous_path(resume))
                 if p.exists()]
        if found:
            raise ValueError(
                f'{checkpoint_dir} holds {", ".join(found)} of a trained run and this start '
                'would overwrite them: resume it (resume:=true), start from its weights '
                f'(initial_checkpoint:={Path(checkpoint_dir) / "latest.pt"}) with another '
                'checkpoint_dir, or set overwrite_checkpoints:=true')

    @classmethod
    def resume(cls, checkpoint_dir: Path, updates_per_transition: float, seed: int = 0,
               warn=None, vehicle_sizes=None, **options) -> Optional['TrainerRuntime']:
        """
        Load the runtime saved in checkpoint_dir.

        The runtime saved in checkpoint_dir/resume.pt (or, when that one is unusable, in
        resume.prev.pt, and warn(message) says so), or None when neither exists.
        vehicle_sizes (observation size, action low, action high), when given, must be the
        saved agent's (ValueError otherwise); options go to the constructor.
        """
        path = Path(checkpoint_dir) / 'resume.pt'
        if not path.exists() and not previous_path(path).exists():
            return None
        if not path.exists():
            if warn is not None:
                warn(f'{path} is missing; resuming from {previous_path(path)}')
            path = previous_path(path)
        agent, state = load_resume_state(path, seed, warn=warn)
        if vehicle_sizes is not None:
            from ua2mdc_ros.policy_runtime import check_vehicle
            try:
                check_vehicle(agent, *vehicle_sizes)
            except ValueError as error:
                raise ValueError(f'{path} cannot be resumed by this trainer: {error} (start '
                                 'with its sizes, or another checkpoint_dir)') from None
        runtime = cls(agent, updates_per_transition, checkpoint_dir, **options)
        runtime.transitions = int(state['trainer']['transitions'])
        runtime.owed = float(state['trainer']['owed'])
        runtime.weights_version = int(state['trainer']['weights_version'])
        return runtime
