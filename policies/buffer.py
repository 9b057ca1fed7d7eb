# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Replay memory with bootstrap masks (UA2-MDC Sec. IV-B, Osband et al. 2016).

Storage is preallocated NumPy arrays; sampling is one vectorised index per field.
Actions are stored in the agent's [-1, 1] scale.
"""

from typing import NamedTuple

import numpy as np
from policies.transition import Transition  # noqa: F401 -- the buffer's unit, named here too
import torch


class ReplaySamples(NamedTuple):
    """
    A batch of K transitions as tensors.

    obs (K, obs_dim), action (K, act_dim), reward (K,), next_obs (K, obs_dim), terminated (K,) as
    0/1 floats, mask (K, num_masks).
    """

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    mask: torch.Tensor


class ReplayBuffer:
    """Ring buffer of capacity T. Each added transition draws num_masks Bernoulli(p) bits."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, num_masks: int,
                 mask_probability: float, rng: np.random.Generator):
        if capacity < 1:
            raise ValueError(f'capacity must be >= 1, got {capacity}')
        if not 0.0 < mask_probability <= 1.0:
            raise ValueError(f'mask probability p must lie in (0, 1], got {mask_probability}')
        self.capacity = capacity
        self.mask_probability = mask_probability
        self.rng = rng
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, action_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.truncated = np.zeros(capacity, dtype=bool)
        self.mask = np.zeros((capacity, num_masks), dtype=bool)
        # slots whose transition was taken back (forget): never sampled, overwritten as usual
        self.forgotten = np.zeros(capacity, dtype=bool)
        self.forgotten_count = 0
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        """Return the transitions that can be sampled (forgotten ones are not)."""
        return self.size - self.forgotten_count

    def forget(self, slots) -> int:
        """
        Take back the transitions in these slots: never sampled again; -> how many were taken.

        A trainer forgets what a vehicle it has come to refuse had sent (issue 44.6). Slots
        stay where they are (the ring's order is kept) and are overwritten as usual; an empty
        or already forgotten slot is left alone.
        """
        taken = 0
        for slot in slots:
            if 0 <= slot < self.size and not self.forgotten[slot]:
                self.forgotten[slot] = True
                taken += 1
        self.forgotten_count += taken
        return taken

    def add(self, obs, unit_action, reward: float, next_obs, terminated: bool,
            truncated: bool) -> None:
        i = self.position
        if self.forgotten[i]:
            self.forgotten[i] = False
            self.forgotten_count -= 1
        self.obs[i] = obs
        self.action[i] = unit_action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.truncated[i] = truncated
        # m_t ~ Ber(p), one bit per critic (Algorithm 1)
        self.mask[i] = self.rng.random(self.mask.shape[1]) < self.mask_probability
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> ReplaySamples:
        if len(self) == 0:
            raise ValueError('cannot sample from an empty replay buffer')
        idx = self.rng.integers(0, self.size, size=batch_size)
        if self.forgotten_count:   # uniform over what is left: draw again where forgotten
            redraw = self.forgotten[idx]
            while redraw.any():
                idx[redraw] = self.rng.integers(0, self.size, size=int(redraw.sum()))
                redraw = self.forgotten[idx]
        return ReplaySamples(
            obs=torch.from_numpy(self.obs[idx]),
            action=torch.from_numpy(self.action[idx]),
            reward=torch.from_numpy(self.reward[idx]),
            next_obs=torch.from_numpy(self.next_obs[idx]),
            terminated=torch.from_numpy(self.terminated[idx]),
            mask=torch.from_numpy(self.mask[idx].astype(np.float32)),
        )

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.obs, self.action, self.reward, self.next_obs,
                                      self.terminated, self.truncated, self.mask,
                                      self.forgotten))

    def state_dict(self) -> dict:
        """Return the filled part as tensors (loadable with torch.load(weights_only=True))."""
        n = self.size
        return {
            'obs': torch.from_numpy(self.obs[:n].copy()),
            'action': torch.from_numpy(self.action[:n].copy()),
            'reward': torch.from_numpy(self.reward[:n].copy()),
            'next_obs': torch.from_numpy(self.next_obs[:n].copy()),
            'terminated': torch.from_numpy(self.terminated[:n].copy()),
            'truncated': torch.from_numpy(self.truncated[:n].copy()),
            'mask': torch.from_numpy(self.mask[:n].copy()),
            'forgotten': torch.from_numpy(self.forgotten[:n].copy()),
            'position': self.position,
            'size': self.size,
        }

    def load_state_dict(self, state: dict) -> None:
        n = int(state['size'])
        if n > self.capacity:
            raise ValueError(f'saved buffer holds {n} transitions, capacity is {self.capacity}')
        for name in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated', 'mask'):
            getattr(self, name)[:n] = state[name].numpy()
        self.forgotten[:] = False   # files from before forgetting have none
        if 'forgotten' in state:
            self.forgotten[:n] = state['forgotten'].numpy()
        self.forgotten_count = int(self.forgotten.sum())
        self.size = n
        self.position = int(state['position'])


def compact_state(state: dict) -> dict:
    """
    Return a state_dict() with each observation stored once, for parking (see expand_state).

    next_obs[i] is obs[i + 1] for every step but an episode's last (and the ring's seam): only
    those rows of next_obs are kept, with their indices. Rows are compared bit for bit, so the
    expanded state is exactly the original, -0.0 and all.
    """
    obs, next_obs = state['obs'], state['next_obs']
    following = torch.roll(obs, -1, dims=0)
    differs = (next_obs.view(torch.int32) != following.view(torch.int32)).any(dim=1)
    rows = differs.nonzero().flatten()
    compact = {name: value for name, value in state.items() if name != 'next_obs'}
    compact.update(next_obs_rows=rows, next_obs_values=next_obs[rows].clone())
    return compact


def expand_state(compact: dict) -> dict:
    """Undo compact_state: the state_dict() it was made from."""
    state = {name: value for name, value in compact.items()
             if name not in ('next_obs_rows', 'next_obs_values')}
    next_obs = torch.roll(compact['obs'], -1, dims=0).clone()
    next_obs[compact['next_obs_rows']] = compact['next_obs_values']
    state['next_obs'] = next_obs
    return state
