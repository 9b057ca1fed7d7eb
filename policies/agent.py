# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What every learner here shares: the push-based interface a trainer (in-process or ROS) drives.

    agent.store(transition)            # one environment step, vehicle units
    metrics = agent.train_step()       # one gradient update on a sampled batch (or None)
    action, diagnostics = agent.act(obs, explore=True)
    agent.state_dict() / agent.load_state_dict(...)

Nothing here owns an environment loop.
"""

import math
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np
from policies.buffer import ReplayBuffer, ReplaySamples, Transition
from policies.decisions import DecisionDiagnostics, NoiseInput
from policies.limits import check_observation
from policies.networks import ActionScaler, count_parameters
from policies.seeding import rng_for
import torch
from torch import nn


class SoftUpdate:
    """
    Polyak averaging of a target network.

    phi' <- (1 - tau) phi' + tau phi for a target network, in place over all its parameters
    in one call (the parameter lists are collected once, not at every update).
    """

    def __init__(self, target: nn.Module, online: nn.Module):
        self.target = list(target.parameters())
        self.online = list(online.parameters())

    @torch.no_grad()
    def __call__(self, tau: float) -> None:
        torch._foreach_lerp_(self.target, self.online, tau)


def gradients_finite(loss: torch.Tensor, parameters) -> bool:
    """
    Check that the loss and every gradient are finite.

    An update that fails this is skipped (and counted) instead of writing NaN into the weights and
    Adam's moments for good.
    """
    if not bool(torch.isfinite(loss)):
        return False
    grads = [p.grad for p in parameters if p.grad is not None]
    return bool(torch.isfinite(torch.nn.utils.get_total_norm(grads)))


def make_target(network: nn.Module, copy_of: nn.Module) -> nn.Module:
    network.load_state_dict(copy_of.state_dict())
    network.requires_grad_(False)
    return network


def make_adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    # fused: one kernel updates every tensor, rather than a Python loop over tensors
    return torch.optim.Adam(module.parameters(), lr=lr, fused=True)


class DecisionGraph(NamedTuple):
    """
    An agent's decision as a module to export to ONNX (policies.files.export), with its inputs.

    The module maps (observation, *settings, *noise) to the six outputs of
    policies.files.export.OUTPUTS;
    noise_inputs say how the ONNX backend draws the random inputs (policies.decisions).
    """

    module: nn.Module
    example_inputs: tuple
    input_names: List[str]
    noise_inputs: List[NoiseInput]
    dynamic_axes: Dict[str, Dict[int, str]]
    extra_outputs: Tuple[str, ...] = ()   # after export.OUTPUTS (a crowd's `member`)


class OffPolicyAgent:
    """Replay memory, action scaling, input checks and (de)serialisation for all algorithms."""

    algorithm: str = ''

    def __init__(self, config, obs_dim: int, action_low: Sequence[float],
                 action_high: Sequence[float], seed: int = 0, num_masks: int = 0,
                 mask_probability: float = 1.0):
        """
        Build the buffer, networks and optimisers of an agent.

        num_masks Bernoulli(mask_probability) bits are stored with each transition (an
        ensemble's bootstrap masks; none by default).
        """
        if obs_dim < 1:
            raise ValueError(f'obs_dim must be >= 1, got {obs_dim}')
        self.config = config
        self.obs_dim = int(obs_dim)
        self.scaler = ActionScaler(action_low, action_high)
        self.action_dim = int(self.scaler.low.numel())
        self.action_low = [float(v) for v in self.scaler.low]
        self.action_high = [float(v) for v in self.scaler.high]
        self.num_masks = int(num_masks)
        self.buffer = ReplayBuffer(config.buffer_size, self.obs_dim, self.action_dim,
                                   self.num_masks, mask_probability, rng_for(seed, 'replay'))
        self.num_updates = 0
        self.skipped_updates = 0      # updates whose loss or gradient was not finite
        # 'bf16': the networks' matmuls of an update run in bfloat16 (update_precision);
        # a training setting like its threads, not part of its weights or config
        self.precision = 'fp32'

    # -- interface ---------------------------------------------------------------------------
    def networks(self) -> Dict[str, nn.Module]:
        """Return the networks a checkpoint holds: every agent here is an actor and a critic."""
        return {'actor': self.actor, 'actor_target': self.actor_target,
                'critic': self.critic, 'critic_target': self.critic_target}

    def optimizers(self) -> Dict[str, torch.optim.Optimizer]:
        return {'actor': self.actor_optimizer, 'critic': self.critic_optimizer}

    def update(self, batch: ReplaySamples) -> Dict[str, float]:
        raise NotImplementedError

    def act(self, obs, explore: bool = True,
            **overrides) -> Tuple[np.ndarray, DecisionDiagnostics]:
        raise NotImplementedError

    @classmethod
    def estimated_parameters(cls, config, obs_dim: int, action_dim: int) -> int:
        """Return the parameters its networks will have (targets included), from sizes alone."""
        raise NotImplementedError

    def decision_graph(self) -> DecisionGraph:
        """Return its decision (deployment and exploration) as one graph to export."""
        raise NotImplementedError

    def deployed_actor_layers(self) -> List[Tuple[torch.Tensor, torch.Tensor]]:
        """
        Return its deployed actor as (weight (out, in), bias (out,)) per layer.

        The noise-free actor that deployment flies, as an MLP with ReLU between layers and tanh
        on the unit action: what a crowd (policies/safety/crowd.py) stacks. ValueError where the
        deployed action is not such an MLP of the observation.
        """
        raise ValueError(f'{self.algorithm} has no deployed actor a crowd can fly')

    # -- shared behaviour --------------------------------------------------------------------
    def prepare_updates(self) -> None:
        """
        Prepare the updates once the networks exist.

        The soft target updates and the actor's parameter list (the actor loss back-propagates into
        these only).
        """
        self.critic_soft_update = SoftUpdate(self.critic_target, self.critic)
        self.actor_soft_update = SoftUpdate(self.actor_target, self.actor)
        self.actor_parameters = list(self.actor.parameters())
        self.critic_parameters = list(self.critic.parameters())

    def set_precision(self, precision: str) -> None:
        """Train in 'fp32' or 'bf16' from the next update (policies.cpu.resolve_precision)."""
        if precision not in ('fp32', 'bf16'):
            raise ValueError(f"precision must be 'fp32' or 'bf16', got {precision!r}")
        self.precision = precision

    def update_precision(self):
        """
        Return the context of an update's forward passes.

        Under bf16, torch.autocast runs the linear layers and batched matmuls in bfloat16;
        every loss casts the networks' outputs back to float32 before using them, so the
        quantile Huber loss, CVaR and the TD targets are float32, as are the weights, their
        gradients, the optimisers and the target updates (outside this context). Backward runs
        outside it too, as torch recommends: it follows the forward's dtypes.
        """
        return torch.autocast('cpu', dtype=torch.bfloat16, enabled=self.precision == 'bf16')

    def store(self, transition: Transition) -> None:
        obs = self.check_obs(transition.obs, 'obs')
        next_obs = self.check_obs(transition.next_obs, 'next_obs')
        action = np.asarray(transition.action, dtype=np.float32)
        if action.shape != (self.action_dim,) or not np.all(np.isfinite(action)):
            raise ValueError(
                f'action must be {self.action_dim} finite values, got {action.tolist()}')
        reward = float(transition.reward)
        if not math.isfinite(reward):
            raise ValueError(f'reward must be finite, got {reward}')
        unit_action = self.scaler.to_unit(torch.from_numpy(action)).numpy()
        self.buffer.add(obs, unit_action, reward, next_obs, bool(transition.terminated),
                        bool(transition.truncated))

    def ready_to_update(self) -> bool:
        return len(self.buffer) >= max(self.config.learning_starts, 1)

    def warm_up(self) -> None:
        """Do the one-off work of a first update now (none here; UA2-MDC compiles its loss)."""

    def train_step(self) -> Optional[Dict[str, float]]:
        """One gradient update on a fresh batch of K transitions, once enough are stored."""
        if not self.ready_to_update():
            return None
        return self.update(self.buffer.sample(self.config.batch_size))

    def check_obs(self, obs, name: str = 'observation') -> np.ndarray:
        return check_observation(obs, self.obs_dim, name)

    def parameter_count(self) -> int:
        """Trainable parameters (target networks excluded), as the paper counts them."""
        return sum(count_parameters(net) for name, net in self.networks().items()
                   if not name.endswith('_target'))

    def state_dict(self) -> Dict[str, Dict[str, torch.Tensor]]:
        return {name: net.state_dict() for name, net in self.networks().items()}

    def load_state_dict(self, state: Dict[str, Dict[str, torch.Tensor]],
                        networks: Optional[Sequence[str]] = None) -> None:
        """
        Load weights after checking every tensor's name, shape and finiteness.

        networks: the networks to load (default all; a policy that only decides needs
        ('actor', 'critic')). Nothing is changed unless the whole set is valid, so a bad set of
        weights leaves the agent as it was.
        """
        everything = self.networks()
        names = sorted(everything) if networks is None else sorted(networks)
        if not set(names) <= set(state) or not set(names) <= set(everything) \
                or not {'actor', 'critic'} <= set(names):
            raise ValueError(f'weights name networks {sorted(state)}, expected {names} '
                             '(at least actor and critic)')
        networks = {name: everything[name] for name in names}
        for name, net in networks.items():
            expected = net.state_dict()
            given = state[name]
            if set(given) != set(expected):
                raise ValueError(f'{name}: tensors {sorted(given)} != {sorted(expected)}')
            for key, tensor in given.items():
                if not isinstance(tensor, torch.Tensor) or tensor.shape != expected[key].shape:
                    raise ValueError(f'{name}.{key}: wrong shape or type')
                if not torch.all(torch.isfinite(tensor)):
                    raise ValueError(f'{name}.{key}: non-finite values')
        with torch.no_grad():
            for name, net in networks.items():
                net.load_state_dict(state[name])

    def training_state_dict(self) -> dict:
        """Optimisers, replay memory and counters: what a resumed run needs beyond weights."""
        return {
            'optimizers': {n: o.state_dict() for n, o in self.optimizers().items()},
            'buffer': self.buffer.state_dict(),
            'generators': {n: g.bit_generator.state for n, g in self.generators().items()},
            'num_updates': self.num_updates,
            'skipped_updates': self.skipped_updates,
        }

    def generators(self) -> Dict[str, np.random.Generator]:
        """Return the NumPy generators this agent owns, saved with a resumable training state."""
        return {'replay': self.buffer.rng}

    def load_training_state_dict(self, state: dict) -> None:
        for name, optimizer in self.optimizers().items():
            optimizer.load_state_dict(state['optimizers'][name])
        self.buffer.load_state_dict(state['buffer'])
        for name, generator in self.generators().items():
            generator.bit_generator.state = state['generators'][name]
        self.num_updates = int(state['num_updates'])
        self.skipped_updates = int(state.get('skipped_updates', 0))

    def _obs_tensor(self, obs) -> torch.Tensor:
        return torch.from_numpy(self.check_obs(obs)).view(1, -1)
