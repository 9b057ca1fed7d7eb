"""The trainer node's logic, ROS-free: store transitions, owe updates, ship weights, resume.

Updates are owed at `updates_per_transition` per stored transition and paid in small chunks,
so receiving transitions never waits for training and no transition is dropped.
"""

import math
import time
from collections import deque
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from policies.agent import OffPolicyAgent
from policies.buffer import Transition
from policies.checkpoint import (checkpoint_dict, load_resume_state, previous_path,
                                 save_checkpoint, save_resume_state, to_bytes, weights_digest)
from ua2mdc_ros.interface import decode_transition
from ua2mdc_ros.weights_auth import WeightsVersion, sign_weights


class TrainerRuntime:
    def __init__(self, agent: OffPolicyAgent, updates_per_transition: float = 1.0,
                 checkpoint_dir: Optional[Path] = None, window: int = 100,
                 max_observation_abs: float = 1e4, max_reward_abs: float = 1e4):
        if updates_per_transition < 0:
            raise ValueError('updates_per_transition must be >= 0')
        self.agent = agent
        # poison limits: a value beyond these never reaches the replay memory
        self.max_observation_abs = float(max_observation_abs)
        self.max_reward_abs = float(max_reward_abs)
        self.updates_per_transition = updates_per_transition
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else None
        self.transitions = 0        # all stored, over resumes
        self.received = 0           # received by this process: what `learned` counts
        self.owed = 0.0
        self.weights_version = 0
        # this process's run, for the weights' versions: a restarted trainer is a later run,
        # so its weights are newer than anything the last run sent, whatever the counter
        self.run = time.time_ns()
        self.rejected = 0
        self.rejected_seen = 0
        self.last_metrics: Dict[str, float] = {}
        self.recent_episodes = deque(maxlen=window)
        self.update_times = deque(maxlen=200)

    def add_message(self, layout, data) -> None:
        """A transition message as received: decoded, checked and stored; every refusal is
        counted in `rejected` and raised as ValueError."""
        try:
            decoded = decode_transition(layout, data)
        except ValueError:
            self.rejected += 1
            raise
        self.add_transition(*decoded)

    def add_transition(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Store one transition (bootstrap masks are drawn here); raises ValueError if bad."""
        try:
            for name, values in (('obs', obs), ('next_obs', next_obs)):
                if np.any(np.abs(np.asarray(values, dtype=np.float64)) >
                          self.max_observation_abs):
                    raise ValueError(f'{name} beyond +-{self.max_observation_abs:g} '
                                     '(max_observation_abs)')
            action = np.asarray(action, dtype=np.float64)
            low, high = np.asarray(self.agent.action_low), np.asarray(self.agent.action_high)
            slack = 1e-6 * (high - low)
            if action.shape == low.shape and not np.all(
                    (action >= low - slack) & (action <= high + slack)):
                # the replay memory would clamp it silently: not what the vehicle did
                raise ValueError(f'action {action.tolist()} outside the vehicle\'s bounds')
            if not abs(float(reward)) <= self.max_reward_abs:
                raise ValueError(f'reward {reward} beyond +-{self.max_reward_abs:g} '
                                 '(max_reward_abs)')
            self.agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
        except ValueError:
            self.rejected += 1
            raise
        self.transitions += 1
        self.received += 1
        if self.agent.ready_to_update():
            self.owed += self.updates_per_transition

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
        return done

    @property
    def learned(self) -> int:
        """Transitions received by this process whose owed updates are all paid: what a paced
        vehicle waits for. Counted from this process's start (not over resumes), so a vehicle
        compares it with what it sent since then (sim_bridge.bridge.TrainerPacing)."""
        return max(self.received - math.ceil(self.owed), 0)

    def record_episode(self, event: dict) -> None:
        self.recent_episodes.append((event.get('outcome'), bool(event.get('success'))))

    def health(self) -> tuple:
        """-> (level, message) for /diagnostics: ERROR when the last update's losses are not
        finite, WARN while transitions are being refused (see rejected_transitions)."""
        bad = [k for k, v in self.last_metrics.items() if not math.isfinite(v)]
        if bad:
            return 'ERROR', f'non-finite {", ".join(bad)} in the last update'
        if self.rejected > self.rejected_seen:
            self.rejected_seen = self.rejected
            return 'WARN', f'{self.rejected} transitions refused so far'
        return 'OK', f'{self.agent.num_updates} updates'

    def stats(self) -> Dict[str, float]:
        n = len(self.recent_episodes)
        times = self.update_times
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and \
            times[-1] > times[0] else 0.0
        return {
            'transitions': self.transitions, 'buffer_size': len(self.agent.buffer),
            'updates': self.agent.num_updates, 'updates_owed': self.owed,
            'update_rate_hz': rate, 'weights_version': self.weights_version,
            'episodes_recent': n,
            'success_rate': sum(s for _, s in self.recent_episodes) / n if n else 0.0,
            'crash_rate': sum(o == 'crashed' for o, _ in self.recent_episodes) / n if n else 0.0,
            'rejected_transitions': self.rejected,
            **{k.replace('/', '_'): v for k, v in self.last_metrics.items()},
        }

    def export_weights(self, key: bytes):
        """The actor and critics (what a policy needs), signed with `key`, under a new version
        (this run, a higher counter) -> (layout, payload) of the weights message."""
        self.weights_version = max(self.weights_version + 1, self.agent.num_updates)
        full = checkpoint_dict(self.agent, {'weights_version': self.weights_version,
                                            'updates': self.agent.num_updates})
        full['weights'] = {k: v for k, v in full['weights'].items() if k in ('actor', 'critic')}
        full['digest'] = weights_digest(full['weights'])
        return sign_weights(key, WeightsVersion(self.run, self.weights_version),
                            self.agent.num_updates, to_bytes(full))

    # -- persistence -------------------------------------------------------------------------
    def save(self) -> None:
        """latest.pt (a policy checkpoint) and resume.pt (all training state), atomically.
        Raises ValueError, writing nothing, when the weights are not finite: the files of the
        last good save stay (and resume.pt keeps its predecessor, resume.prev.pt)."""
        if self.checkpoint_dir is None:
            return
        meta = {'weights_version': self.weights_version, 'updates': self.agent.num_updates}
        save_checkpoint(self.checkpoint_dir / 'latest.pt', self.agent, meta)
        save_resume_state(self.checkpoint_dir / 'resume.pt', self.agent, {
            'trainer': {'transitions': self.transitions, 'owed': self.owed,
                        'weights_version': self.weights_version}}, meta)

    @staticmethod
    def check_fresh_start(checkpoint_dir: Optional[Path], overwrite: bool) -> None:
        """A fresh start must not overwrite a trained run's files unless asked (ValueError)."""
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
               warn=None) -> Optional['TrainerRuntime']:
        """The runtime saved in checkpoint_dir/resume.pt (or, when that one is unusable, in
        resume.prev.pt, and warn(message) says so), or None when neither exists."""
        path = Path(checkpoint_dir) / 'resume.pt'
        if not path.exists() and not previous_path(path).exists():
            return None
        if not path.exists():
            if warn is not None:
                warn(f'{path} is missing; resuming from {previous_path(path)}')
            path = previous_path(path)
        agent, state = load_resume_state(path, seed, warn=warn)
        runtime = cls(agent, updates_per_transition, checkpoint_dir)
        runtime.transitions = int(state['trainer']['transitions'])
        runtime.owed = float(state['trainer']['owed'])
        runtime.weights_version = int(state['trainer']['weights_version'])
        return runtime
