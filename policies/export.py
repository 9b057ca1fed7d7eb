# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The whole decision as one ONNX graph, for a vehicle computer without PyTorch.

    export_onnx(agent, 'policy.onnx', weights_version=0)

UA2-MDC (eq. 9): inputs `observation` (obs_dim,), `alpha` and `ucb_lambda` (scalars), and the
candidates' parameter noise, two inputs per noisy layer l: `noise_in_l` (C, in_l) and
`noise_out_l` (C, out_l), the factorised noise f(eps) = sign(eps) sqrt(|eps|) of C candidates.
A candidate whose noise is zero is the noise-free action (the mean weights), so deployment
passes zeros in row 0 and exploration passes C random rows: the caller draws the noise
(`noise_shapes` says its shapes), the graph is the same for both modes.
Outputs: `command` (action_dim,) in vehicle units, then the uncertainty terms of
/ua2mdc/uncertainty for the chosen candidate: `cvar_mean`, `epistemic_std`, `ucb_score`,
`aleatoric_spread`, `candidate_spread`.

TD3 / DDPG: inputs `observation` and `action_noise` (action_dim,) in the actor's [-1, 1] scale
(zeros in deployment); outputs `command` = the scaled clip(mu(s) + noise, -1, 1) and the
critics' mean and std of Q there as `cvar_mean` / `epistemic_std` (as TD3.act reports them).

The model's metadata (`ua2mdc` key, JSON) carries what the runtime needs: algorithm, sizes,
bounds, the decision defaults of the configuration, parameter count, weights version.
"""

import json
from typing import List, Optional, Tuple
import warnings

from policies.agent import OffPolicyAgent
from policies.alarm import AlarmCalibration, CALIBRATION_KEY
from policies.config import config_to_dict
import torch
from torch import nn

OUTPUTS = ('command', 'cvar_mean', 'epistemic_std', 'ucb_score', 'aleatoric_spread',
           'candidate_spread')
METADATA_KEY = 'ua2mdc'
OPSET = 17


def _critic_forward(critic, obs_and_action: torch.Tensor) -> torch.Tensor:
    """(C, in) shared by all E critics -> (E, C, outputs), as EnsembleCritic.forward."""
    x = obs_and_action
    last = len(critic.layers) - 1
    for index, layer in enumerate(critic.layers):
        x = torch.matmul(x, layer.weight) + layer.bias     # broadcasts (C, in) over E
        if index != last:
            x = torch.relu(x)
    return x


class UA2MDCDecision(nn.Module):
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
        quantiles = _critic_forward(self.critic, torch.cat([obs, candidates], dim=-1))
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


class TD3Decision(nn.Module):
    def __init__(self, agent):
        super().__init__()
        self.actor = agent.actor
        self.critic = agent.critic
        self.register_buffer('centre', agent.scaler.centre.clone())
        self.register_buffer('half_range', agent.scaler.half_range.clone())

    def forward(self, observation, action_noise):
        obs = observation.view(1, -1)
        unit = torch.clamp(self.actor(obs)[0] + action_noise, -1.0, 1.0)
        q = _critic_forward(self.critic, torch.cat([obs, unit.view(1, -1)], dim=-1))[:, 0, 0]
        q_mean = q.mean()
        q_std = (q - q_mean).pow(2).mean().sqrt()
        zero = torch.zeros(())
        return self.centre + unit * self.half_range, q_mean, q_std, q_mean, zero, zero


def noise_shapes(agent) -> List[Tuple[str, int]]:
    """(input name, width) of each noise input of a UA2-MDC graph, in order."""
    shapes = []
    for index, layer in enumerate(agent.actor.layers):
        shapes += [(f'noise_in_{index}', layer.in_features),
                   (f'noise_out_{index}', layer.out_features)]
    return shapes


def export_metadata(agent: OffPolicyAgent, weights_version: int,
                    alarm: Optional[AlarmCalibration] = None) -> dict:
    """Return what the ONNX runtime needs beside the graph (the crash alarm runs beside it)."""
    return {
        'algorithm': agent.algorithm, 'obs_dim': agent.obs_dim,
        'action_low': agent.action_low, 'action_high': agent.action_high,
        'config': config_to_dict(agent.config), 'parameter_count': agent.parameter_count(),
        'weights_version': int(weights_version),
        'noise_inputs': noise_shapes(agent) if agent.algorithm == 'ua2mdc' else [],
        **({CALIBRATION_KEY: alarm.to_dict()} if alarm is not None else {}),
    }


def export_onnx(agent: OffPolicyAgent, path, weights_version: int = 0,
                alarm: Optional[AlarmCalibration] = None) -> None:
    """Write the agent's decision (module docstring) to an ONNX file, with its crash alarm."""
    import onnx
    obs = torch.zeros(agent.obs_dim)
    if agent.algorithm == 'ua2mdc':
        module = UA2MDCDecision(agent)
        shapes = noise_shapes(agent)
        count = 3  # any example count: the candidate axis is dynamic
        noise = tuple(torch.zeros(count, width) for _, width in shapes)
        args = (obs, torch.tensor(agent.config.cvar_alpha), torch.tensor(0.0), *noise)  # examples
        names = ['observation', 'alpha', 'ucb_lambda', *(name for name, _ in shapes)]
        dynamic = {name: {0: 'candidates'} for name, _ in shapes}
    else:
        module = TD3Decision(agent)
        args = (obs, torch.zeros(agent.action_dim))
        names = ['observation', 'action_noise']
        dynamic = {}
    module.eval()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter('ignore')  # the TorchScript exporter's deprecation notices
        torch.onnx.export(module, args, str(path), input_names=names, output_names=list(OUTPUTS),
                          dynamic_axes=dynamic, opset_version=OPSET, dynamo=False)
    model = onnx.load(str(path))
    entry = model.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = json.dumps(export_metadata(agent, weights_version, alarm))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
