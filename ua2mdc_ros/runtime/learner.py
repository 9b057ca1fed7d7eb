# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer's learning side, ROS-free: store transitions, pay owed updates, sign, keep files.

A `Learner` runs in the trainer's learner process (ua2mdc_ros.runtime.learner_process), away from
the ROS thread. Each transition stored owes `updates_per_transition` updates (once learning has
started); `run_owed_updates` pays them. Owed updates beyond `max_updates_owed` (vehicles faster
than the learner) are forgone and counted, never silently skipped. `learned` is how many of the
transitions stored by this process have all their updates paid: what paced vehicles wait for. The
weights it ships are signed (`export_weights`); `checkpoint` and `resume` keep its state in its
checkpoint_dir (ua2mdc_ros.runtime.trainer_files).

best.pt is kept by validation (`begin_validation` / `finish_validation`, every `validate_every`
training episodes when a vehicle can fly validation episodes: ua2mdc_ros.runtime.
validation_flights), by the rule `train` keeps it by (ua2mdc_ros.runtime.validation_rule);
until a first validation is scored, by the weaker rule of the training episodes' outcomes.
A validation a stop cuts short is asked again after the restart, on its weights (`cut_short`).
"""

from collections import deque
import dataclasses
import math
from pathlib import Path
import time
from typing import Callable, Dict, Iterable, Optional

from policies.agent import OffPolicyAgent
from policies.buffer import Transition
from policies.files.checkpoint import checkpoint_dict, POLICY_NETWORKS, to_bytes
from ua2mdc_ros.runtime.learner_settings import config_overrides, LearnerSettings
from ua2mdc_ros.runtime.trainer_files import policy_meta, TrainerFiles
from ua2mdc_ros.runtime.validation_flights import WeightsUnderTest
from ua2mdc_ros.runtime.validation_rule import (TrainingWindowTracker, Validation,
                                                ValidationTracker)
from ua2mdc_ros.wire.weights_auth import sign_weights, WeightsVersion


class Learner:
    def __init__(self, agent: OffPolicyAgent, updates_per_transition: float = 1.0,
                 checkpoint_dir: Optional[Path] = None, max_updates_owed: float = 10_000.0,
                 validate_every: int = 0, validation_episodes: int = 50):
        if updates_per_transition < 0:
            raise ValueError('updates_per_transition must be >= 0')
        self.agent = agent
        self.updates_per_transition = updates_per_transition
        self.max_updates_owed = float(max_updates_owed)
        self.files = TrainerFiles(checkpoint_dir)
        self.transitions = 0        # all stored, over resumes
        self.stored_here = 0        # stored by this process: what `learned` counts from
        # where this process's first transition goes in the ring: store index -> slot
        self.first_slot = agent.buffer.position
        self.forgotten = 0          # transitions taken back (forget)
        self.owed = 0.0
        self.updates_forgone = 0.0  # owed beyond max_updates_owed: counted, not paid
        self.weights_version = 0
        # the run, for the weights' versions: set at a fresh start, kept by resume.pt, so a
        # policy that follows this run follows it over the trainer's restarts (and a fresh
        # trainer is another run, which such a policy refuses)
        self.run = time.time_ns()
        self.checkpoint_failures = 0
        self.last_metrics: Dict[str, float] = {}
        self.update_times = deque(maxlen=200)
        self.training_window = TrainingWindowTracker()   # best.pt, by the weaker rule
        self.validate_every = int(validate_every)     # training episodes (0: no validation)
        self.validation_episodes = int(validation_episodes)
        self.validation = ValidationTracker()         # best.pt by validation, the safe streak
        self.validations = 0                          # asked, over resumes: the next one's id
        self.validations_skipped = 0      # due while one flew, or cut short and given up
        self.last_validation: Optional[Validation] = None
        self.under_test: Optional[WeightsUnderTest] = None   # of the validation in the air
        # a validation the last stop cut short: its weights fly till it is asked again
        self.cut_short: Optional[WeightsUnderTest] = None

    def store(self, transitions: Iterable[Transition]) -> int:
        """Store transitions (in the order they arrived), owing their updates; -> how many."""
        count = 0
        for transition in transitions:
            self.agent.store(transition)
            self.stored_here += 1
            self.transitions += 1
            count += 1
            if self.agent.ready_to_update():
                self.owed += self.updates_per_transition
        if self.owed > self.max_updates_owed:
            self.updates_forgone += self.owed - self.max_updates_owed
            self.owed = self.max_updates_owed
        return count

    def forget(self, indices: Iterable[int]) -> int:
        """
        Take back transitions this process stored (by store index); -> how many were taken.

        One stored `capacity` or more stores ago is overwritten already: nothing to take back.
        """
        buffer = self.agent.buffer
        slots = [(self.first_slot + i) % buffer.capacity for i in indices
                 if 0 <= i < self.stored_here and self.stored_here - i <= buffer.capacity]
        taken = buffer.forget(slots)
        self.forgotten += taken
        return taken

    def run_owed_updates(self, max_updates: int) -> int:
        """Pay up to max_updates owed updates; -> how many were run."""
        done = 0
        while self.owed >= 1.0 and done < max_updates:
            metrics = self.agent.train_step()
            if metrics is None:
                break
            self.last_metrics = metrics
            self.owed -= 1.0
            done += 1
            self.update_times.append(time.monotonic())
        return done

    @property
    def learned(self) -> int:
        """Transitions stored by this process whose owed updates are all paid."""
        return max(self.stored_here - math.ceil(self.owed), 0)

    # -- reporting ---------------------------------------------------------------------------
    def stats(self) -> Dict[str, float]:
        """Return the learner's statistics of /ua2mdc/training (the losses under their names)."""
        times = self.update_times
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and \
            times[-1] > times[0] else 0.0
        return {'transitions': self.transitions, 'buffer_size': len(self.agent.buffer),
                'transitions_forgotten': self.forgotten,
                'updates': self.agent.num_updates, 'updates_owed': self.owed,
                'updates_forgone': self.updates_forgone, 'update_rate_hz': rate,
                'weights_version': self.weights_version,
                'updates_skipped': self.agent.skipped_updates,
                **self.validation_stats(),
                **{k.replace('/', '_'): v for k, v in self.last_metrics.items()}}

    def export_weights(self, key: bytes):
        """
        Sign and serialise the weights a policy needs.

        The actor and critics, signed with `key`, under a new version (this run, a higher
        counter) -> (layout, payload) of the weights message.
        """
        return self.sign(key, self.weights_to_ship())

    def weights_to_ship(self, for_best: bool = False) -> WeightsUnderTest:
        """Return the weights to ship now: the newest under a new version, or those cut short."""
        if self.cut_short is not None:   # while it waits to be asked again, its weights fly
            return self.cut_short
        self.weights_version = max(self.weights_version + 1, self.agent.num_updates)
        return self.weights_now(for_best)

    def sign(self, key: bytes, weights: WeightsUnderTest):
        return sign_weights(key, WeightsVersion(self.run, weights.version), weights.updates,
                            weights.shipped)

    def weights_now(self, for_best: bool) -> WeightsUnderTest:
        """Return the weights as they are, under the current version (and best.pt's bytes)."""
        version, updates = self.weights_version, self.agent.num_updates

        def body(meta: dict) -> bytes:
            return to_bytes(checkpoint_dict(self.agent, meta, POLICY_NETWORKS))
        return WeightsUnderTest(0, self.training_window.episodes, version, updates,
                                body({'weights_version': version, 'updates': updates}),
                                body(policy_meta(self.agent, version, self.run)) if for_best
                                else b'')

    # -- persistence: ua2mdc_ros.runtime.trainer_files -------------------------------------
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

    def end_episode(self, crashed: bool, success: bool) -> Optional[dict]:
        """
        Take a training episode's outcome; -> the new best window when best.pt was written.

        The weaker rule writes best.pt only while no validation has been scored. Raises
        ValueError or OSError when best.pt could not be written (the window still counts as
        the best one, so the next better window is held to it).
        """
        if not self.training_window.add(crashed, success) or self.validation.best is not None:
            return None
        best = self.training_window.best
        self.files.save_best(self.agent, self.weights_version, self.run,
                             f"training window: the {best['window']} episodes ending at episode "
                             f"{best['episode']} ({best['crashes']} crashes, "
                             f"{best['successes']} successes)")
        return best

    # -- validation: ua2mdc_ros.runtime.validation_flights ----------------------------------
    def validation_due(self, can_validate: bool) -> bool:
        """Whether the training episode just ended calls for a validation (and none is out)."""
        episodes = self.training_window.episodes
        due = bool(self.validate_every and can_validate and episodes % self.validate_every == 0
                   and self.agent.num_updates)   # no policy takes untrained weights
        if due and self.holds_weights:   # one flies, or one cut short is asked first: skipped
            self.validations_skipped += 1
        if self.cut_short is not None and not can_validate:   # no vehicle to fly it: given up
            self.cut_short, self.validations_skipped = None, self.validations_skipped + 1
        if self.cut_short is not None:
            return True
        return due and self.under_test is None

    @property
    def holds_weights(self) -> bool:
        """Whether no newer weights may ship: a validation's fly, in the air or cut short."""
        return self.under_test is not None or self.cut_short is not None

    def begin_validation(self, key: bytes) -> tuple:
        """
        Pay every owed update and sign the weights under test (or take those cut short).

        -> (id, episodes, training episode, (layout, payload) of the weights message). The
        caller ships those weights and then ships nothing till finish_validation, so that the
        weights the policies fly are the weights under test.
        """
        if self.cut_short is None:   # (one asked again: its owed updates are for later ones)
            self.run_owed_updates(math.ceil(self.owed))
        weights, self.cut_short = self.weights_to_ship(for_best=True), None
        self.validations += 1
        self.under_test = dataclasses.replace(weights, request_id=self.validations)
        return (self.validations, self.validation_episodes, weights.training_episode,
                self.sign(key, weights))

    def finish_validation(self, request_id: int, result: Optional[dict]) -> Optional[dict]:
        """
        Take a validation's score (None: void) -> its validation.csv row, or None.

        Keeps best.pt by the rule, writes the row, and saves resume.pt at once so that a restart
        resumes the tracker with it. Raises ValueError or OSError when a file was not written.
        """
        if self.under_test is None or self.under_test.request_id != request_id:
            return None
        weights = self.under_test.policy
        self.under_test = None
        if result is None:
            return None
        validation = Validation.from_dict(result)
        is_best = self.validation.add(validation)
        self.last_validation = validation
        row = validation.row(is_best)
        if is_best:
            self.files.save_best_bytes(weights, f'validation after training episode '
                                                f'{validation.episode}: {validation.summary()}')
        self.files.write_validation(row, validation.episode)
        self.save()
        return row

    def validation_stats(self) -> Dict[str, float]:
        best, last = self.validation.best, self.last_validation
        return {'validations': self.validations, 'validations_skipped': self.validations_skipped,
                'validation_safe_in_a_row': self.validation.safe_in_a_row,
                'validating': float(self.holds_weights),
                **({} if last is None else {'validation_crashes': last.crashes,
                                            'validation_successes': last.successes}),
                **({} if best is None else {'best_validation_episode': best.episode,
                                            'best_validation_crashes': best.crashes,
                                            'best_validation_successes': best.successes})}

    def save(self) -> None:
        """Write latest.pt and resume.pt atomically (TrainerFiles.save)."""
        cut_short = self.under_test or self.cut_short   # a stop now cuts it short
        self.files.save(self.agent, {'transitions': self.transitions, 'owed': self.owed,
                                     'weights_version': self.weights_version, 'run': self.run,
                                     'precision': self.agent.precision,
                                     'training_window': self.training_window.state_dict(),
                                     'validation': self.validation.state_dict(),
                                     'validations': self.validations,
                                     'cut_short': dataclasses.asdict(cut_short)
                                     if cut_short else None})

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
               warn=None, vehicle_sizes=None, **options) -> Optional['Learner']:
        """
        Return the learner saved in checkpoint_dir (TrainerFiles.load), or None if none is.

        vehicle_sizes, when given, must be the saved agent's (ValueError otherwise); options go
        to the constructor.
        """
        saved = TrainerFiles(checkpoint_dir).load(seed, warn, vehicle_sizes)
        if saved is None:
            return None
        agent, counters = saved
        learner = cls(agent, updates_per_transition, checkpoint_dir, **options)
        learner.transitions = int(counters['transitions'])
        learner.owed = float(counters['owed'])
        learner.weights_version = int(counters['weights_version'])
        learner.run = int(counters.get('run', learner.run))   # older files: a new run
        agent.set_precision(counters.get('precision', 'fp32'))   # older files trained in fp32
        if 'training_window' in counters:    # older files: the window starts afresh
            learner.training_window.load_state_dict(counters['training_window'])
        if 'validation' in counters:         # older files: validation starts afresh
            learner.validation.load_state_dict(counters['validation'])
            learner.validations = int(counters['validations'])
        if counters.get('cut_short') is not None and learner.validate_every:
            learner.cut_short = WeightsUnderTest(**counters['cut_short'])
        learner.files.resume_validation_log(learner.training_window.episodes)
        return learner


# -- opening one: resumed, from a checkpoint, or fresh --------------------------------------
def open_learner(settings: LearnerSettings, log: Callable[[str, str], None]):
    """Resume the learner in checkpoint_dir, or start one; -> (Learner, facts for the node)."""
    from policies.cpu import run_precision
    from policies.files.checkpoint import (agent_from_checkpoint, make_agent, read_checkpoint,
                                           remove_stale_temp_files)
    from policies.registry import config_from_dict, default_config
    from policies.seeding import seed_everything
    from ua2mdc_ros.wire.interface import check_vehicle
    folder = Path(settings.checkpoint_dir) if settings.checkpoint_dir else None
    if folder is not None and folder.is_dir():
        stale = remove_stale_temp_files(folder)
        if stale:
            log('info', f'removed {stale} temporary files of an interrupted save in {folder}')
    sizes = (settings.observation_size, list(settings.action_low), list(settings.action_high))
    options = {'max_updates_owed': settings.max_updates_owed,
               'validate_every': settings.validate_every,
               'validation_episodes': settings.validation_episodes}
    learner = Learner.resume(folder, settings.updates_per_transition, settings.seed,
                             lambda text: log('warn', text), vehicle_sizes=sizes, **options) \
        if (settings.resume and folder) else None
    resumed = learner is not None
    if learner is None:
        Learner.check_fresh_start(folder, settings.overwrite_checkpoints)
        seed_everything(settings.seed)
        if settings.initial_checkpoint:
            agent = agent_from_checkpoint(read_checkpoint(settings.initial_checkpoint),
                                          settings.seed, settings.buffer_size)
            check_vehicle(agent, *sizes)
            origin = f'{agent.algorithm} from {settings.initial_checkpoint}'
        else:
            config = config_from_dict(settings.algorithm, {
                **dataclasses.asdict(default_config(settings.algorithm)),
                'buffer_size': settings.buffer_size, **config_overrides(settings.config)})
            agent = make_agent(settings.algorithm, settings.observation_size, sizes[1], sizes[2],
                               config, settings.seed)
            origin = f'a fresh {settings.algorithm}'
        learner = Learner(agent, settings.updates_per_transition, folder, **options)
        log('info', f'training {origin} ({agent.parameter_count():,} parameters), '
                    f'trainer run {learner.run}')
    else:
        log('info', f'resumed from {folder}: {learner.agent.num_updates} updates, '
                    f'{len(learner.agent.buffer)} transitions, trainer run {learner.run}')
        if learner.cut_short is not None:
            log('info', 'the last stop cut the validation after training episode '
                        f'{learner.cut_short.training_episode} short: it is asked again at the '
                        "next training episode's end, and its weights (version "
                        f'{learner.cut_short.version}) fly till it is scored')
    precision, why = run_precision(settings.precision, learner.agent.precision if resumed
                                   else None, option='precision:=')
    learner.agent.set_precision(precision)
    log('info', f'precision {precision} ({why})')
    lost = learner.lost_since_checkpoint(resumed) or {}
    if lost:
        log('warn', f'the last trainer in {folder} stopped without its final checkpoint '
                    '(killed, or its final save failed, a full disk for one: its log says '
                    f"which): its last {lost['updates']} updates and {lost['transitions']} "
                    'transitions were lost')
    return learner, {'lost_at_last_stop': lost, 'run': learner.run,
                     'checkpoint_dir': None if folder is None else str(folder)}


def learning_health(stats: Dict[str, float], metrics: Dict[str, float],
                    forgone_before: float) -> tuple:
    """
    -> (level, message) of the learning, from a learner's stats() and last losses.

    ERROR when the last update's losses are not finite, WARN when updates were forgone since
    forgone_before (the count at the last look).
    """
    bad = [k for k, v in metrics.items() if not math.isfinite(v)]
    if bad:
        return 'ERROR', f'non-finite {", ".join(bad)} in the last update'
    if stats['updates_forgone'] > forgone_before:
        return 'WARN', (f"{stats['updates_forgone']:.0f} owed updates forgone: vehicles step "
                        'faster than the learner (pace them: max_unlearned)')
    return 'OK', f"{stats['updates']} updates"
