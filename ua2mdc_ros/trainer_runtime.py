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
import json
import math
import os
from pathlib import Path
import threading
import time
from typing import Dict, Optional

import numpy as np
from policies.agent import OffPolicyAgent
from policies.buffer import Transition
from policies.checkpoint import (checkpoint_dict, load_resume_state, previous_path,
                                 save_checkpoint, save_resume_state, to_bytes, weights_digest)
from policies.limits import DEFAULT_MAX_VALUE_ABS
from ua2mdc_ros.interface import check_vehicle, decode_transition, SEQUENCE_MODULUS
from ua2mdc_ros.weights_auth import sign_weights, WeightsVersion


class VehicleRefused(ValueError):
    """A vehicle the trainer cannot learn from; `first` is True for the refusal itself."""

    def __init__(self, message: str, first: bool):
        super().__init__(message)
        self.first = first


LEAVE_AFTER_S = 10.0   # a refused vehicle silent this long has left: its refusal ends
PROGRESS_FILE = 'progress.json'   # in checkpoint_dir: how far learning came (write_progress)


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
        return 'OK', f'{self.stored} transitions stored, none lost{unheard}'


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
        # the run, for the weights' versions: set at a fresh start, kept by resume.pt, so a
        # policy that follows this run follows it over the trainer's restarts (and a fresh
        # trainer is another run, which such a policy refuses)
        self.run = time.time_ns()
        self.alarms_seen = (0, 0.0)
        self.checkpoint_failures = 0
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
            self.intake.append((stats, transition))
            return
        stats.held.append(transition)
        if transition.terminated or transition.truncated:
            self.vet(stats)     # a whole episode within our sizes and bounds

    def vet(self, stats: VehicleStats) -> None:
        """Take a vehicle in: what it sent while unvetted goes to the learner."""
        stats.vetted = True
        while stats.held:
            self.intake.append((stats, stats.held.popleft()))

    def refuse_vehicle(self, stats: VehicleStats, message: str) -> None:
        """Refuse a vehicle as a whole: nothing it held back is stored (counted refused)."""
        first = stats.refusal is None
        stats.refusal = message
        stats.refused += len(stats.held)
        stats.held.clear()
        stats.vetted = stats.declared = False
        raise VehicleRefused(message, first)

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
        agent = self.agent
        return (f'this trainer learns {agent.obs_dim} observations and {agent.action_dim} '
                f'actions within {agent.action_low}..{agent.action_high}')

    def check_sizes(self, stats: VehicleStats, obs_size: int, action_low, action_high=None):
        """Refuse the vehicle (VehicleRefused) unless its sizes (and bounds, if given) are ours."""
        agent = self.agent
        fits = obs_size == agent.obs_dim and len(action_low) == agent.action_dim
        if fits and action_high is not None:
            fits = np.allclose(action_low, agent.action_low) and \
                np.allclose(action_high, agent.action_high)
        if fits:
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
        agent = self.agent
        refuse = ValueError if stats.declared else \
            (lambda message: self.refuse_vehicle(stats, message + ': the vehicle is refused'))
        if np.size(obs) != agent.obs_dim or action.size != agent.action_dim:
            raise refuse(f'{stats.name} sends {np.size(obs)} observations and {action.size} '
                         f'actions; {self.trainer_shape()}')
        low, high = np.asarray(agent.action_low), np.asarray(agent.action_high)
        slack = 1e-6 * (high - low)
        if not np.all((action >= low - slack) & (action <= high + slack)):
            # the replay memory would clamp it: not what the vehicle did
            raise refuse(f"{stats.name} sent action {action.tolist()}, outside the trainer's "
                         f'bounds ({self.trainer_shape()})')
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
        if event.get('event') == 'start' and 'observation_size' in event:
            # parse_episode_event has checked the fields' types and ranges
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
                            'weights_version': self.weights_version, 'run': self.run}}, meta)

    def write_progress(self, clean: bool = False) -> None:
        """
        Note how far learning has come (progress.json, each second and at the final save).

        A trainer killed before its final checkpoint leaves clean false, so the next start can
        say what was lost (lost_since_checkpoint).
        """
        if self.checkpoint_dir is None:
            return
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        path = self.checkpoint_dir / PROGRESS_FILE
        temporary = path.with_name(f'.{PROGRESS_FILE}.tmp')
        temporary.write_text(json.dumps({'run': self.run, 'updates': self.agent.num_updates,
                                         'transitions': self.transitions, 'clean': clean}))
        os.replace(temporary, path)

    def lost_since_checkpoint(self, resumed: bool) -> Optional[Dict[str, int]]:
        """
        Return what a killed predecessor learned after its last checkpoint (progress.json).

        resumed: this runtime continues that run from its last checkpoint (else: a fresh start,
        the predecessor never wrote one). -> {'updates': n, 'transitions': m}, or None when it
        stopped cleanly (or never ran).
        """
        path = None if self.checkpoint_dir is None else self.checkpoint_dir / PROGRESS_FILE
        try:
            progress = json.loads(path.read_text())
            updates, transitions = int(progress['updates']), int(progress['transitions'])
            clean, run = progress['clean'] is True, int(progress['run'])
        except (AttributeError, OSError, ValueError, KeyError, TypeError):
            return None
        if clean or (resumed and run != self.run):
            return None
        kept = (self.agent.num_updates, self.transitions) if resumed else (0, 0)
        return {'updates': max(updates - kept[0], 0),
                'transitions': max(transitions - kept[1], 0)}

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
            try:
                check_vehicle(agent, *vehicle_sizes)
            except ValueError as error:
                raise ValueError(f'{path} cannot be resumed by this trainer: {error} (start '
                                 'with its sizes, or another checkpoint_dir)') from None
        runtime = cls(agent, updates_per_transition, checkpoint_dir, **options)
        runtime.transitions = int(state['trainer']['transitions'])
        runtime.owed = float(state['trainer']['owed'])
        runtime.weights_version = int(state['trainer']['weights_version'])
        runtime.run = int(state['trainer'].get('run', runtime.run))   # older files: a new run
        return runtime
