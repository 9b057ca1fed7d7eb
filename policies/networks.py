# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Networks: the noisy actor, the plain actor, and the vectorised critic ensemble.

Shape convention (written once, asserted in the losses):
    critic outputs are (ensemble, batch, outputs): E critics, B state-action pairs, N quantiles
    (N = 1 for the scalar critics of TD3 and DDPG).
Actions inside the networks live in [-1, 1]; `ActionScaler` maps them to a vehicle's bounds.
"""

import math
from typing import Optional, Sequence

import torch
from torch import nn


class NoisyLinear(nn.Module):
    """
    Linear layer with factorised Gaussian parameter noise (Fortunato et al., 2017, Sec. 3).

    w = mu_w + sigma_w * (f(eps_out) f(eps_in)^T),  b = mu_b + sigma_b * f(eps_out),
    f(x) = sign(x) sqrt(|x|). Initialisation as in the paper's factorised case:
    mu ~ U[-1/sqrt(p), 1/sqrt(p)], sigma = sigma0 / sqrt(p), p = in_features.
    """

    def __init__(self, in_features: int, out_features: int, sigma0: float = 0.5):
        super().__init__()
        self.in_features = in_features
        self.out_features = out_features
        bound = 1.0 / math.sqrt(in_features)
        self.weight_mu = nn.Parameter(
            torch.empty(out_features, in_features).uniform_(-bound, bound))
        self.bias_mu = nn.Parameter(torch.empty(out_features).uniform_(-bound, bound))
        self.weight_sigma = nn.Parameter(torch.full((out_features, in_features), sigma0 * bound))
        self.bias_sigma = nn.Parameter(torch.full((out_features,), sigma0 * bound))

    @staticmethod
    def scaled_noise(shape: Sequence[int]) -> torch.Tensor:
        """F(eps) = sign(eps) sqrt(|eps|), eps ~ N(0, 1)."""
        eps = torch.randn(*shape)
        return torch.copysign(eps.abs().sqrt_(), eps)  # = sign(eps) sqrt(|eps|), in 3 ops

    def forward(
        self, x: torch.Tensor, eps_in: Optional[torch.Tensor], eps_out: Optional[torch.Tensor]
    ) -> torch.Tensor:
        """
        X: (S, B, in) with noise (S, 1, in) and (S, 1, out) -- S noise draws; or no noise.

        The factorised noise never materialises S weight matrices:
        x (sigma_w * eps_out eps_in^T)^T = ((x * eps_in) sigma_w^T) * eps_out.
        """
        if eps_in is None:
            return nn.functional.linear(x, self.weight_mu, self.bias_mu)
        if eps_in.shape[0] == 1:
            # one draw (training): forming the noisy weights costs less than a second matmul
            outer = torch.outer(eps_out.view(-1), eps_in.view(-1))
            weight = torch.addcmul(self.weight_mu, self.weight_sigma, outer)
            bias = torch.addcmul(self.bias_mu, self.bias_sigma, eps_out.view(-1))
            return nn.functional.linear(x, weight, bias)
        mean = nn.functional.linear(x, self.weight_mu, self.bias_mu)
        noise = nn.functional.linear(x * eps_in, self.weight_sigma) + self.bias_sigma
        return mean + noise * eps_out


class NoisyActor(nn.Module):
    """Deterministic-policy actor whose parameters are noisy (UA2-MDC, Sec. IV-A)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int],
                 sigma0: float = 0.5):
        super().__init__()
        sizes = [obs_dim, *hidden_sizes, action_dim]
        self.layers = nn.ModuleList(
            NoisyLinear(n_in, n_out, sigma0) for n_in, n_out in zip(sizes[:-1], sizes[1:]))

    def _forward(self, obs: torch.Tensor, num_draws: int) -> torch.Tensor:
        """Obs (B, obs_dim) -> (S, B, action_dim) with S = num_draws fresh draws (0: no noise)."""
        x = obs.unsqueeze(0)
        last = len(self.layers) - 1
        for index, layer in enumerate(self.layers):
            if num_draws:
                eps_in = NoisyLinear.scaled_noise((num_draws, 1, layer.in_features))
                eps_out = NoisyLinear.scaled_noise((num_draws, 1, layer.out_features))
                x = layer(x, eps_in, eps_out)
            else:
                x = layer(x, None, None)
            # ReLU in place: the layer's backward needs its inputs, not this output
            x = torch.tanh(x) if index == last else x.relu_()
        return x

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """One fresh noise draw shared by the batch: mu_theta~(s), (B, A). Used in training."""
        return self._forward(obs, 1)[0]

    def candidates(self, obs: torch.Tensor, num_candidates: int) -> torch.Tensor:
        """Candidate actions, each its own noise draw (Algorithm 1): (num_candidates, B, A)."""
        if num_candidates < 1:
            raise ValueError(f'num_candidates must be >= 1, got {num_candidates}')
        return self._forward(obs, num_candidates)

    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Noise-free action from the mean weights: (B, A)."""
        return self._forward(obs, 0)[0]


class Actor(nn.Module):
    """Plain deterministic actor of DDPG and TD3: MLP, ReLU hidden, tanh output."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int]):
        super().__init__()
        sizes = [obs_dim, *hidden_sizes]
        layers: list = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(n_in, n_out), nn.ReLU(inplace=True)]
        layers += [nn.Linear(sizes[-1], action_dim), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class EnsembleLinear(nn.Module):
    """
    E independent linear layers held in one weight (E, in, out), applied in one batched matmul.

    Each member is initialised like torch.nn.Linear: U[-1/sqrt(in), 1/sqrt(in)].
    """

    def __init__(self, ensemble_size: int, in_features: int, out_features: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(
            torch.empty(ensemble_size, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(
            torch.empty(ensemble_size, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """X: (B, in), shared by all members, or (E, B, in) -> (E, B, out)."""
        if x.dim() == 2:
            x = x.expand(self.weight.shape[0], -1, -1)  # a broadcast view, not E copies
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleCritic(nn.Module):
    """
    E critics Z_phi_k(s, a) in one module, one forward for the whole ensemble.

    Returns (ensemble, batch, num_outputs): quantiles z_1..z_N for UA2-MDC, one Q for TD3/DDPG.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int],
                 ensemble_size: int, num_outputs: int):
        super().__init__()
        self.ensemble_size = ensemble_size
        self.num_outputs = num_outputs
        sizes = [obs_dim + action_dim, *hidden_sizes, num_outputs]
        self.layers = nn.ModuleList(
            EnsembleLinear(ensemble_size, n_in, n_out)
            for n_in, n_out in zip(sizes[:-1], sizes[1:]))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Obs (B, obs_dim), action (B, action_dim) -> (E, B, num_outputs)."""
        x = torch.cat([obs, action], dim=-1)
        last = len(self.layers) - 1
        for index, layer in enumerate(self.layers):
            x = layer(x)
            if index != last:
                x = x.relu_()  # in place: the layer's backward needs its inputs, not this output
        return x


def broadcast_forward(critic: EnsembleCritic, obs_and_action: torch.Tensor) -> torch.Tensor:
    """
    Return (E, C, outputs) for (C, in) rows shared by all E critics, as EnsembleCritic.forward.

    Written with matmul, which broadcasts the rows over the ensemble, for the exported ONNX
    graphs (whose candidate axis C is dynamic).
    """
    x = obs_and_action
    last = len(critic.layers) - 1
    for index, layer in enumerate(critic.layers):
        x = torch.matmul(x, layer.weight) + layer.bias
        if index != last:
            x = torch.relu(x)
    return x


class ActionScaler:
    """Maps actions between the agent's [-1, 1] and the vehicle's per-axis [low, high]."""

    def __init__(self, low: Sequence[float], high: Sequence[float]):
        self.low = torch.as_tensor(low, dtype=torch.float32)
        self.high = torch.as_tensor(high, dtype=torch.float32)
        if self.low.shape != self.high.shape or self.low.dim() != 1:
            raise ValueError('action low and high must be 1-D and of the same length')
        if not torch.all(torch.isfinite(self.low) & torch.isfinite(self.high)):
            raise ValueError('action bounds must be finite')
        if not torch.all(self.high > self.low):
            raise ValueError('every action high must exceed its low')
        self.half_range = (self.high - self.low) / 2.0
        self.centre = (self.high + self.low) / 2.0

    def to_vehicle(self, unit_action: torch.Tensor) -> torch.Tensor:
        return self.centre + unit_action * self.half_range

    def to_unit(self, action: torch.Tensor) -> torch.Tensor:
        return ((action - self.centre) / self.half_range).clamp(-1.0, 1.0)


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters of a module."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def mlp_parameters(sizes: Sequence[int]) -> int:
    """Return the weights and biases of an MLP with these layer widths (inputs first)."""
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))
