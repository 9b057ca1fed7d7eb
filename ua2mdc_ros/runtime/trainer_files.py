# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Where a trainer's work is kept: latest.pt, resume.pt and progress.json in its checkpoint_dir.

- latest.pt: a policy checkpoint of the weights (what a policy node or `evaluate` can load);
- best.pt: the weights of the best validation so far (ua2mdc_ros.runtime.validation_rule), or,
  until one is scored, at the end of the best window of training episodes (the weaker rule,
  TrainingWindowTracker); its metadata says which;
- validation.csv: one row per validation, with `train`'s columns;
- resume.pt: all training state (weights, optimisers, replay memory, generators) and the
  trainer's own counters, from which a restarted trainer goes on exactly (resume.prev.pt keeps
  the one before, should the newest be unreadable);
- progress.json: how far learning had come a second ago, so the next start can say what a
  killed trainer learned after its last checkpoint.
Every file is written aside and renamed into place, so a kill never leaves half a file.
"""

import json
import os
from pathlib import Path
from typing import Dict, Optional, Tuple

from policies.agent import OffPolicyAgent
from policies.files.checkpoint import (atomic_write_bytes, check_finite, from_bytes,
                                       load_resume_state, previous_path, save_checkpoint,
                                       save_resume_state, to_bytes)
from ua2mdc_ros.logs.training_log import CsvLog
from ua2mdc_ros.runtime.validation_rule import FIELDS
from ua2mdc_ros.wire.interface import check_vehicle

PROGRESS_FILE = 'progress.json'


def policy_meta(agent: OffPolicyAgent, weights_version: int, run: int) -> dict:
    """
    Return a policy checkpoint's metadata (latest.pt, best.pt).

    The trainer run too: a policy restarted from the file follows this run only.
    """
    return {'weights_version': int(weights_version), 'updates': agent.num_updates,
            'trainer_run': int(run)}


class TrainerFiles:
    """A trainer's checkpoint_dir (None: it keeps nothing, and every method does nothing)."""

    def __init__(self, checkpoint_dir: Optional[Path]):
        self.folder = Path(checkpoint_dir) if checkpoint_dir else None
        self.validation_log: Optional[CsvLog] = None   # opened at the first validation
        self.validation_rows_kept = 0                   # a fresh run starts it afresh

    def check_writable(self) -> None:
        """Raise ValueError now, at start, if the folder cannot be made or written to."""
        if self.folder is None:
            return
        probe = self.folder / '.write_check.tmp'
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            probe.write_bytes(b'')
            probe.unlink()
        except OSError as error:
            raise ValueError(f'checkpoint_dir {self.folder} cannot be written '
                             f'({error.strerror or error}): give a folder this user can write, '
                             'or none to keep no files') from None

    def save(self, agent: OffPolicyAgent, counters: dict) -> None:
        """
        Write latest.pt and resume.pt; `counters` are the trainer's own (transitions, owed, ...).

        Raises ValueError, writing nothing, when the weights are not finite: the files of the last
        good save stay (and resume.pt keeps its predecessor, resume.prev.pt).
        """
        if self.folder is None:
            return
        meta = policy_meta(agent, counters['weights_version'], counters['run'])
        save_checkpoint(self.folder / 'latest.pt', agent, meta)
        save_resume_state(self.folder / 'resume.pt', agent, {'trainer': counters}, meta)

    def save_best(self, agent: OffPolicyAgent, weights_version: int, run: int,
                  best_by: str) -> None:
        """Write best.pt (a policy checkpoint), atomically; ValueError if not finite."""
        if self.folder is not None:
            save_checkpoint(self.folder / 'best.pt', agent,
                            {**policy_meta(agent, weights_version, run), 'best_by': best_by})

    def save_best_bytes(self, weights: bytes, best_by: str) -> None:
        """Write best.pt from weights kept as bytes (a policy checkpoint), atomically."""
        if self.folder is None:
            return
        saved = from_bytes(weights)
        check_finite(saved['weights'])
        saved['metadata']['best_by'] = best_by
        atomic_write_bytes(self.folder / 'best.pt', to_bytes(saved))

    def resume_validation_log(self, training_episodes: int) -> None:
        """Keep validation.csv's rows up to the episode the run resumes at (CsvLog)."""
        self.validation_rows_kept = training_episodes

    def write_validation(self, row: dict, episode: int) -> None:
        """Add a row to validation.csv (train's columns: validation_rule.FIELDS)."""
        if self.folder is None:
            return
        if self.validation_log is None:
            self.validation_log = CsvLog(self.folder / 'validation.csv', FIELDS,
                                         self.validation_rows_kept)
        self.validation_log.write(row)

    def write_progress(self, run: int, updates: int, transitions: int, clean: bool) -> None:
        """Note how far learning has come; clean false until the final save of a clean stop."""
        if self.folder is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / PROGRESS_FILE
        temporary = path.with_name(f'.{PROGRESS_FILE}.tmp')
        temporary.write_text(json.dumps({'run': run, 'updates': updates,
                                         'transitions': transitions, 'clean': clean}))
        os.replace(temporary, path)

    def lost_since_checkpoint(self, run: int, kept: Tuple[int, int],
                              resumed: bool) -> Optional[Dict[str, int]]:
        """
        Return what a killed predecessor learned after its last checkpoint (progress.json).

        kept: the (updates, transitions) this trainer starts from; resumed: it continues run
        `run` from its last checkpoint (else: a fresh start, the predecessor never wrote one).
        -> {'updates': n, 'transitions': m}, or None when it stopped cleanly (or never ran).
        """
        try:
            progress = json.loads((self.folder / PROGRESS_FILE).read_text())
            updates, transitions = int(progress['updates']), int(progress['transitions'])
            clean, previous_run = progress['clean'] is True, int(progress['run'])
        except (TypeError, OSError, ValueError, KeyError):
            return None
        if clean or (resumed and previous_run != run):
            return None
        kept = kept if resumed else (0, 0)
        return {'updates': max(updates - kept[0], 0),
                'transitions': max(transitions - kept[1], 0)}

    def check_fresh_start(self, overwrite: bool) -> None:
        """Refuse a fresh start over a trained run's files unless asked (ValueError)."""
        if self.folder is None or overwrite:
            return
        resume = self.folder / 'resume.pt'
        found = [p.name for p in (self.folder / 'latest.pt', resume, previous_path(resume))
                 if p.exists()]
        if found:
            raise ValueError(
                f'{self.folder} holds {", ".join(found)} of a trained run and this start '
                'would overwrite them: resume it (resume:=true), start from its weights '
                f'(initial_checkpoint:={self.folder / "latest.pt"}) with another '
                'checkpoint_dir, or set overwrite_checkpoints:=true')

    def load(self, seed: int = 0, warn=None,
             vehicle_sizes=None) -> Optional[Tuple[OffPolicyAgent, dict]]:
        """
        Return (agent, the trainer's counters) of resume.pt, or None when there is none.

        resume.prev.pt stands in for a missing or unusable resume.pt (and warn(message) says
        so). vehicle_sizes (observation size, action low, action high), when given, must be the
        saved agent's (ValueError otherwise).
        """
        if self.folder is None:
            return None
        path = self.folder / 'resume.pt'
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
        return agent, state['trainer']
