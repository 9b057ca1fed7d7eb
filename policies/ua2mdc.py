# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
UA2-MDC: Uncertainty-Aware Actor with Multiple Distributional Critics (paper Sec. IV, Alg. 1).

One noisy actor mu_theta~ proposes candidate actions; M quantile critics Z_phi_k, each trained
on its own bootstrap-masked samples, score them with CVaR_alpha; the action is the UCB argmax.

Choices where the paper is silent (also in the README):
- target networks are soft-updated with tau = 0.005;
- the target actor draws its own fresh parameter noise at every update (as NoisyNet targets do);
- the std across critics is the population std (correction 0), so M = 1 gives 0, not NaN;
- the masked critic loss averages over all K samples of the batch (eq. 6 as written: the
  expectation over D_K of m x loss), so a masked sample contributes zero, not a re-weighting.
"""

from typing import Dict, Sequence, Tuple

import numpy as np
from policies.agent import (DecisionDiagnostics, DecisionGraph, gradients_finite, make_adam,
                            make_target, OffPolicyAgent)
from policies.buffer import ReplaySamples
from policies.config import UA2MDCConfig
from policies.decisions import CANDIDATE_NOISE, NoiseInput, resolve_decision
from policies.losses import (cvar_from_quantiles, quantile_huber_loss, quantile_midpoints,
                             warm_up_quantile_loss)
from policies.networks import broadcast_forward, EnsembleCritic, mlp_parameters, NoisyActor
from policies.seeding import rng_for
import torch
from torch import nn


class UA2MDC(OffPolicyAgent):
    algorithm = 'ua2mdc'

    def __init__(self, config: UA2MDCConfig, obs_dim: int, action_low: Sequence[float],
                 action_high: Sequence[float], seed: int = 0):
        # one bootstrap mask per critic (Sec. IV-B), drawn as each transition is stored
        super().__init__(config, obs_dim, action_low, action_high, seed,
                         num_masks=config.num_critics, mask_probability=config.mask_probability)
        c = config
        # a risk-conditioned agent's networks see alpha as one more input (after the state)
        inputs = obs_dim + 1 if c.risk_conditioned else obs_dim
        self.actor = NoisyActor(inputs, self.action_dim, c.hidden_sizes, c.noise_sigma0)
        self.actor_target = make_target(
            NoisyActor(inputs, self.action_dim, c.hidden_sizes, c.noise_sigma0), self.actor)
        self.critic = EnsembleCritic(inputs, self.action_dim, c.hidden_sizes, c.num_critics,
                                     c.num_quantiles)
        self.critic_target = make_target(
            EnsembleCritic(inputs, self.action_dim, c.hidden_sizes, c.num_critics,
                           c.num_quantiles), self.critic)
        if c.risk_conditioned:
            self.risk_rng = rng_for(seed, 'risk_levels')
        self.actor_optimizer = make_adam(self.actor, c.actor_lr)
        self.critic_optimizer = make_adam(self.critic, c.critic_lr)
        self.prepare_updates()
        self.tau_hat = quantile_midpoints(c.num_quantiles)

    def generators(self):
        if not self.config.risk_conditioned:
            return super().generators()
        return {**super().generators(), 'risk_levels': self.risk_rng}

    def conditioned(self, obs: torch.Tensor, alpha) -> torch.Tensor:
        """Return the networks' input: obs (B, obs_dim), and alpha if risk-conditioned."""
        if not self.config.risk_conditioned:
            return obs
        level = torch.as_tensor(alpha, dtype=obs.dtype).reshape(-1, 1).expand(obs.shape[0], 1)
        return torch.cat([obs, level], dim=-1)

    def sample_risk_levels(self, k: int) -> torch.Tensor:
        """Draw a risk-conditioned update's alpha per sample, ~ Uniform[risk_alpha_min, 1]."""
        low = self.config.risk_alpha_min
        return torch.from_numpy(self.risk_rng.uniform(low, 1.0, k).astype(np.float32))

    def warm_up(self) -> None:
        """Compile the quantile loss for this agent's updates now rather than at the first."""
        c = self.config
        warm_up_quantile_loss(c.num_critics, c.batch_size, c.num_quantiles, c.kappa)

    def critic_loss(self, batch: ReplaySamples,
                    alpha: torch.Tensor = None) -> Tuple[torch.Tensor, torch.Tensor]:
        """
        Eq. (6) with the targets of eq. (7).

        Each critic's quantile Huber loss on its own bootstrap-masked samples, E_{D_K}[m_k x
        loss_k], summed over the M critics (so each critic gets exactly the gradient of its own
        loss). -> (loss, masks (M, K)). A risk-conditioned agent's alpha (K,) is each sample's
        level: the critics and the target actor see the sample's own.
        """
        c = self.config
        k, m = batch.obs.shape[0], c.num_critics
        obs, next_obs = self.conditioned(batch.obs, alpha), self.conditioned(batch.next_obs, alpha)
        # .float(): under bf16 (update_precision) the networks' outputs are bfloat16; the
        # targets and the loss are float32 either way (a no-op in fp32)
        with torch.no_grad():
            next_action = self.actor_target(next_obs).float()                    # mu_theta~'(s')
            next_quantiles = self.critic_target(next_obs, next_action).float()   # (M, K, N)
            not_done = (1.0 - batch.terminated).view(1, k, 1)  # truncation still bootstraps
            target = batch.reward.view(1, k, 1) + c.gamma * not_done * next_quantiles
        quantiles = self.critic(obs, batch.action).float()                       # (M, K, N)
        per_sample = quantile_huber_loss(quantiles, target, self.tau_hat, c.kappa)  # (M, K)
        mask = batch.mask.t()                                                    # (M, K)
        assert per_sample.shape == mask.shape == (m, k)
        return (mask * per_sample).mean(dim=1).sum(), mask

    def actor_loss(self, batch: ReplaySamples, alpha: torch.Tensor = None) -> torch.Tensor:
        """
        Eq. (8).

        The actor ascends the mean over critics (and samples) of CVaR_alpha of Z(s, mu_theta~(s));
        -> minus that mean. A risk-conditioned agent ascends each sample's CVaR at its own alpha.
        """
        alpha = self.config.cvar_alpha if alpha is None else alpha
        obs = self.conditioned(batch.obs, alpha)
        action = self.actor(obs).float()                                         # mu_theta~(s)
        cvar = cvar_from_quantiles(self.critic(obs, action).float(), alpha)
        return -cvar.mean()                                                      # over (M, K)

    def update(self, batch: ReplaySamples) -> Dict[str, float]:
        """
        One step of Algorithm 1's learning.

        The critics, then the actor, each followed by its soft target update.
        """
        c = self.config
        alpha = self.sample_risk_levels(batch.obs.shape[0]) if c.risk_conditioned else None
        with self.update_precision():
            critic_loss, mask = self.critic_loss(batch, alpha)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        if gradients_finite(critic_loss, self.critic_parameters):
            self.critic_optimizer.step()
            # soft target update phi' <- (1 - tau) phi' + tau phi while phi is still in cache;
            # the actor update below reads neither
            self.critic_soft_update(c.tau)
        else:
            self.skipped_updates += 1

        with self.update_precision():
            actor_loss = self.actor_loss(batch, alpha)
        self.actor_optimizer.zero_grad(set_to_none=True)
        # gradients for the actor's parameters only: the critic's weight gradients are skipped
        actor_loss.backward(inputs=self.actor_parameters)
        if gradients_finite(actor_loss, self.actor_parameters):
            self.actor_optimizer.step()
            self.actor_soft_update(c.tau)                                        # theta~'
        else:
            self.skipped_updates += 1
        self.num_updates += 1
        return {
            'losses/critic': critic_loss.item() / c.num_critics,
            'losses/actor': actor_loss.item(),
            'values/cvar': -actor_loss.item(),
            'values/mask_fraction': mask.mean().item(),
            'updates/skipped': float(self.skipped_updates),
        }

    @torch.no_grad()
    def score_candidates(self, obs: torch.Tensor, candidates: torch.Tensor, alpha: float,
                         ucb_lambda: float):
        """Eq. (9) terms for C candidate actions (C, A) at one network input obs (1, inputs)."""
        num = candidates.shape[0]
        quantiles = self.critic(obs.expand(num, -1), candidates)                 # (M, C, N)
        cvar = cvar_from_quantiles(quantiles, alpha)                             # (M, C)
        cvar_mean = cvar.mean(dim=0)                                             # zeta^mean
        cvar_std = cvar.std(dim=0, correction=0)                                 # zeta^std
        return quantiles, cvar_mean, cvar_std, cvar_mean + ucb_lambda * cvar_std

    @torch.no_grad()
    def act(self, obs, explore: bool = True, alpha: float = None, ucb_lambda: float = None,
            num_candidates: int = None) -> Tuple[np.ndarray, DecisionDiagnostics]:
        """
        UCB choice among noisy candidates (Algorithm 1, eq. 9).

        explore=True: num_candidates noisy draws scored with ucb_lambda (training).
        explore=False (deploy): the noise-free action plus num_candidates - 1 noisy draws,
        scored with deploy_lambda (0: highest mean CVaR; < 0: also penalise disagreement).
        alpha, ucb_lambda, num_candidates override the configuration for this decision.
        """
        alpha, ucb_lambda, num = resolve_decision(self.config, explore, alpha, ucb_lambda,
                                                  num_candidates)
        obs_t = self.conditioned(self._obs_tensor(obs), alpha)   # the dial: alpha retunes it
        if explore:
            candidates = self.actor.candidates(obs_t, num)[:, 0]                 # (C, A)
        else:
            parts = [self.actor.mean_action(obs_t)]
            if num > 1:
                parts.append(self.actor.candidates(obs_t, num - 1)[:, 0])
            candidates = torch.cat(parts)                                        # (C, A)
        quantiles, cvar_mean, cvar_std, score = self.score_candidates(
            obs_t, candidates, alpha, ucb_lambda)
        best = int(torch.argmax(score))
        diagnostics = DecisionDiagnostics(
            cvar_mean=float(cvar_mean[best]),
            epistemic_std=float(cvar_std[best]),
            ucb_score=float(score[best]),
            aleatoric_spread=float(quantiles[:, best].std(dim=-1, correction=0).mean()),
            candidate_spread=float(candidates.std(dim=0, correction=0).mean()),
            alpha=alpha,
            ucb_lambda=float(ucb_lambda),
        )
        return self.scaler.to_vehicle(candidates[best]).numpy(), diagnostics

    def deployed_actor_layers(self):
        """Return each noisy layer's mean weights mu: the noise-free action deployment flies."""
        if self.config.risk_conditioned:
            raise ValueError('a risk-conditioned actor takes alpha as an input: it cannot '
                             'join a crowd')
        return [(layer.weight_mu.detach().clone(), layer.bias_mu.detach().clone())
                for layer in self.actor.layers]

    @classmethod
    def estimated_parameters(cls, config: UA2MDCConfig, obs_dim: int, action_dim: int) -> int:
        """Return the noisy actor (mu and sigma) and M quantile critics, targets included."""
        inputs = obs_dim + int(config.risk_conditioned)   # alpha is an input
        hidden = list(config.hidden_sizes)
        actor = 2 * mlp_parameters([inputs, *hidden, action_dim])
        critics = config.num_critics * mlp_parameters(
            [inputs + action_dim, *hidden, config.num_quantiles])
        return 2 * (actor + critics)

    def decision_graph(self) -> DecisionGraph:
        """
        Eq. (9) as one graph: observation, alpha, lambda and the candidates' parameter noise.

        Two noise inputs per noisy layer l, `noise_in_l` (C, in_l) and `noise_out_l` (C, out_l):
        a zero row is the noise-free action, so the graph serves deployment and exploration.
        """
        noise = []
        for index, layer in enumerate(self.actor.layers):
            noise += [NoiseInput(f'noise_in_{index}', layer.in_features, CANDIDATE_NOISE),
                      NoiseInput(f'noise_out_{index}', layer.out_features, CANDIDATE_NOISE)]
        count = 3   # any example count: the candidate axis is dynamic
        examples = (torch.zeros(self.obs_dim), torch.tensor(self.config.cvar_alpha),
                    torch.tensor(0.0), *(torch.zeros(count, n.width) for n in noise))
        return DecisionGraph(
            UA2MDCDecision(self), examples,
            ['observation', 'alpha', 'ucb_lambda', *(n.name for n in noise)], noise,
            {n.name: {0: 'candidates'} for n in noise})


class UA2MDCDecision(nn.Module):
    """UA2MDC.act with its noise as inputs, in operations the ONNX exporter takes."""

    def __init__(self, agent):
        super().__init__()
        self.actor = agent.actor
        self.critic = agent.critic
        self.num_quantiles = agent.config.num_quantiles
        self.risk_conditioned = agent.config.risk_conditioned   # alpha is a network input too
        self.register_buffer('centre', agent.scaler.centre.clone())
        self.register_buffer('half_range', agent.scaler.half_range.clone())

    def forward(self, observation, alpha, ucb_lambda, *noise):
        x = observation.view(1, -1)
        if self.risk_conditioned:
            x = torch.cat([x, alpha.view(1, 1).to(x.dtype)], dim=-1)
        inputs = x
        last = len(self.actor.layers) - 1
        for index, layer in enumerate(self.actor.layers):
            eps_in, eps_out = noise[2 * index], noise[2 * index + 1]
            # factorised noise, as NoisyLinear: x W^T with W = mu + sigma * (eps_out eps_in^T)
            mean = x @ layer.weight_mu.t() + layer.bias_mu
            noisy = ((x * eps_in) @ layer.weight_sigma.t() + layer.bias_sigma) * eps_out
            x = mean + noisy
            x = torch.tanh(x) if index == last else torch.relu(x)
        candidates = x                                                         # (C, A)
        count = candidates.shape[0]
        obs = inputs.expand(count, -1)
        quantiles = broadcast_forward(self.critic, torch.cat([obs, candidates], dim=-1))
        # CVaR weights of eq. (5) for this alpha (policies.losses.cvar_weights)
        i = torch.arange(self.num_quantiles, dtype=quantiles.dtype)
        covered = torch.clamp(alpha * self.num_quantiles - i, 0.0, 1.0)
        cvar = quantiles @ (covered / (alpha * self.num_quantiles))           # (M, C)
        cvar_mean = cvar.mean(dim=0)
        cvar_std = (cvar - cvar_mean).pow(2).mean(dim=0).sqrt()               # population std
        score = cvar_mean + ucb_lambda * cvar_std
        best = torch.argmax(score)
        chosen = quantiles[:, best]                                            # (M, N)
        chosen_centred = chosen - chosen.mean(dim=-1, keepdim=True)
        aleatoric = chosen_centred.pow(2).mean(dim=-1).sqrt().mean()
        spread = (candidates - candidates.mean(dim=0)).pow(2).mean(dim=0).sqrt().mean()
        command = self.centre + candidates[best] * self.half_range
        return command, cvar_mean[best], cvar_std[best], score[best], aleatoric, spread
