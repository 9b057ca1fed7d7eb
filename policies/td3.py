# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
TD3 and DDPG, the paper's baselines.

TD3 (Fujimoto et al., 2018) and, with one critic and no delay or smoothing, DDPG
(Lillicrap et al., 2015): the paper's baselines, on the same networks, buffer and loop.
"""

from typing import Dict, Sequence, Tuple

import numpy as np
from policies.agent import (DecisionDiagnostics, DecisionGraph, gradients_finite, make_adam,
                            make_target, OffPolicyAgent)
from policies.buffer import ReplaySamples
from policies.config import TD3Config
from policies.decisions import ACTION_NOISE, NoiseInput
from policies.networks import Actor, broadcast_forward, EnsembleCritic, mlp_parameters
from policies.seeding import rng_for
import torch
from torch import nn


class TD3(OffPolicyAgent):
    algorithm = 'td3'   # make_agent names it from the registry: td3 or ddpg

    def __init__(self, config: TD3Config, obs_dim: int, action_low: Sequence[float],
                 action_high: Sequence[float], seed: int = 0):
        super().__init__(config, obs_dim, action_low, action_high, seed)
        c = config
        self.actor = Actor(obs_dim, self.action_dim, c.hidden_sizes)
        self.actor_target = make_target(Actor(obs_dim, self.action_dim, c.hidden_sizes),
                                        self.actor)
        self.critic = EnsembleCritic(obs_dim, self.action_dim, c.hidden_sizes, c.num_critics, 1)
        self.critic_target = make_target(
            EnsembleCritic(obs_dim, self.action_dim, c.hidden_sizes, c.num_critics, 1),
            self.critic)
        self.actor_optimizer = make_adam(self.actor, c.actor_lr)
        self.critic_optimizer = make_adam(self.critic, c.critic_lr)
        self.prepare_updates()
        self.action_rng = rng_for(seed, 'exploration')
        self._last_actor_loss = float('nan')

    def generators(self):
        return {**super().generators(), 'actions': self.action_rng}

    def critic_loss(self, batch: ReplaySamples) -> Tuple[torch.Tensor, torch.Tensor]:
        """
        Return the critics' loss: mean squared TD error to a clipped double-Q target.

        The sum over the E critics of each one's mean squared TD error against the clipped
        double-Q target, y = r + gamma (1 - terminated) min_e Q'_e(s', a') with the smoothed
        a' = clip(mu'(s') + clip(eps, -c, c), -1, 1). -> (loss, Q(s, a) of shape (E, K, 1)).
        """
        c = self.config
        k = batch.obs.shape[0]
        with torch.no_grad():
            noise = (torch.randn_like(batch.action) * c.target_policy_noise).clamp(
                -c.target_noise_clip, c.target_noise_clip)
            # .float(): the networks' outputs are bfloat16 under bf16, the loss float32
            next_action = (self.actor_target(batch.next_obs).float() + noise).clamp(-1.0, 1.0)
            next_q = self.critic_target(batch.next_obs, next_action).float().min(
                dim=0).values                                                    # (K, 1)
            not_done = 1.0 - batch.terminated.view(k, 1)  # truncation still bootstraps
            target = batch.reward.view(k, 1) + c.gamma * not_done * next_q
        q = self.critic(batch.obs, batch.action).float()                         # (E, K, 1)
        return ((q - target.unsqueeze(0)) ** 2).mean(dim=(1, 2)).sum(), q

    def actor_loss(self, batch: ReplaySamples) -> torch.Tensor:
        """Return -Q_1(s, mu(s)) over the batch: the actor ascends the first critic."""
        return -self.critic(batch.obs, self.actor(batch.obs).float())[0].float().mean()

    def update(self, batch: ReplaySamples) -> Dict[str, float]:
        """Update the critics every step; the actor and all targets every policy_delay steps."""
        c = self.config
        with self.update_precision():
            critic_loss, q = self.critic_loss(batch)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        if gradients_finite(critic_loss, self.critic_parameters):
            self.critic_optimizer.step()
        else:
            self.skipped_updates += 1
        self.num_updates += 1

        if self.num_updates % c.policy_delay == 0:
            # targets move every policy_delay updates; the critic's while it is still in cache
            self.critic_soft_update(c.tau)
            with self.update_precision():
                actor_loss = self.actor_loss(batch)
            self.actor_optimizer.zero_grad(set_to_none=True)
            # gradients for the actor's parameters only
            actor_loss.backward(inputs=self.actor_parameters)
            if gradients_finite(actor_loss, self.actor_parameters):
                self.actor_optimizer.step()
                self.actor_soft_update(c.tau)
            else:
                self.skipped_updates += 1
            self._last_actor_loss = actor_loss.item()
        return {
            'losses/critic': critic_loss.item() / c.num_critics,
            'losses/actor': self._last_actor_loss,
            'values/q': q.mean().item(),
            'updates/skipped': float(self.skipped_updates),
        }

    @torch.no_grad()
    def act(self, obs, explore: bool = True, random_warmup: bool = None,
            **overrides) -> Tuple[np.ndarray, DecisionDiagnostics]:
        """
        Mu(s), plus Gaussian noise while exploring.

        Uniform random before learning starts (random_warmup None: while this agent's buffer holds
        too few transitions to learn; a policy node that trains nothing itself says True or False).

        Diagnostics: the critics' mean and std of Q at the chosen action (alpha = 1: a mean;
        scalar critics model no return distribution, so the aleatoric spread is 0).
        """
        obs_t = self._obs_tensor(obs)
        if random_warmup is None:
            random_warmup = not self.ready_to_update()
        if explore and random_warmup:
            unit = torch.from_numpy(
                self.action_rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32))
        else:
            unit = self.actor(obs_t)[0]
            if explore and self.config.exploration_noise > 0:
                noise = self.action_rng.normal(0.0, self.config.exploration_noise, self.action_dim)
                unit = (unit + torch.from_numpy(noise.astype(np.float32))).clamp(-1.0, 1.0)
        q = self.critic(obs_t, unit.view(1, -1))[:, 0, 0]                         # (E,)
        q_mean, q_std = float(q.mean()), float(q.std(correction=0))
        diagnostics = DecisionDiagnostics(
            cvar_mean=q_mean, epistemic_std=q_std, ucb_score=q_mean, aleatoric_spread=0.0,
            candidate_spread=0.0, alpha=1.0, ucb_lambda=0.0)
        return self.scaler.to_vehicle(unit).numpy(), diagnostics

    def deployed_actor_layers(self):
        """Return the actor's linear layers (mu(s) without exploration noise)."""
        return [(layer.weight.detach().clone(), layer.bias.detach().clone())
                for layer in self.actor.net if isinstance(layer, nn.Linear)]

    @classmethod
    def estimated_parameters(cls, config: TD3Config, obs_dim: int, action_dim: int) -> int:
        """Return the actor and the critics (one Q each), targets included."""
        hidden = list(config.hidden_sizes)
        actor = mlp_parameters([obs_dim, *hidden, action_dim])
        critics = config.num_critics * mlp_parameters([obs_dim + action_dim, *hidden, 1])
        return 2 * (actor + critics)

    def decision_graph(self) -> DecisionGraph:
        """Return mu(s) + `action_noise` (zeros deployed) as one graph, with Q's mean and std."""
        noise = [NoiseInput('action_noise', self.action_dim, ACTION_NOISE,
                            self.config.exploration_noise)]
        return DecisionGraph(TD3Decision(self), (torch.zeros(self.obs_dim),
                                                 torch.zeros(self.action_dim)),
                             ['observation', 'action_noise'], noise, {})


class TD3Decision(nn.Module):
    """TD3.act with its action noise as an input, in operations the ONNX exporter takes."""

    def __init__(self, agent):
        super().__init__()
        self.actor = agent.actor
        self.critic = agent.critic
        self.register_buffer('centre', agent.scaler.centre.clone())
        self.register_buffer('half_range', agent.scaler.half_range.clone())

    def forward(self, observation, action_noise):
        obs = observation.view(1, -1)
        unit = torch.clamp(self.actor(obs)[0] + action_noise, -1.0, 1.0)
        q = broadcast_forward(self.critic, torch.cat([obs, unit.view(1, -1)], dim=-1))[:, 0, 0]
        q_mean = q.mean()
        q_std = (q - q_mean).pow(2).mean().sqrt()
        zero = torch.zeros(())
        return self.centre + unit * self.half_range, q_mean, q_std, q_mean, zero, zero
