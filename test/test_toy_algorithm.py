# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A fourth algorithm, written and registered here alone, flies through every backend and tool.

The toy is a linear deterministic actor, tanh(W s + b), with one scalar critic, trained by a
one-step actor-critic update. Nothing outside this file knows it: registering its spec (for this
module's tests only) is all it takes for checkpoints (with their size check), the policy
runtime of policy_node, ONNX export and the ONNX backend, and `evaluate` to work with it. The
commands are checked against the actor computed here with NumPy from the saved weights.
"""

from dataclasses import dataclass
import json
from typing import Tuple

import numpy as np
from policies.agent import DecisionGraph, OffPolicyAgent
from policies.buffer import ReplaySamples
from policies.decisions import ACTION_NOISE, DecisionDiagnostics, NoiseInput
from policies.files.checkpoint import (make_agent, read_checkpoint, save_checkpoint,
                                       validate_checkpoint)
from policies.networks import EnsembleCritic, mlp_parameters
from policies.registry import AlgorithmSpec, register_algorithm, REGISTRY
import pytest
from sim_bridge.rollout import run_episode
from sim_bridge.windy_lander import WindyLunarLander
import torch
from torch import nn
from ua2mdc_ros.runtime.policy_loading import checkpoint_decision_settings, load_policy
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.tools import evaluate

OBS_DIM, LOW, HIGH = 8, [-1.0, -1.0], [1.0, 1.0]


@dataclass(frozen=True)
class ToyConfig:
    buffer_size: int = 10_000
    gamma: float = 0.99
    hidden_sizes: Tuple[int, ...] = (16,)   # the critic's
    batch_size: int = 32
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    exploration_noise: float = 0.3
    learning_starts: int = 64


class ToyDecision(nn.Module):
    def __init__(self, agent):
        super().__init__()
        self.actor, self.critic = agent.actor, agent.critic
        self.register_buffer('centre', agent.scaler.centre.clone())
        self.register_buffer('half_range', agent.scaler.half_range.clone())

    def forward(self, observation, action_noise):
        obs = observation.view(1, -1)
        unit = torch.clamp(self.actor(obs)[0] + action_noise, -1.0, 1.0)
        q = self.critic(obs, unit.view(1, -1))[0, 0, 0]
        zero = torch.zeros(())
        return self.centre + unit * self.half_range, q, zero, q, zero, zero


class ToyAgent(OffPolicyAgent):
    algorithm = 'toy'

    def __init__(self, config: ToyConfig, obs_dim, action_low, action_high, seed=0):
        super().__init__(config, obs_dim, action_low, action_high, seed)
        torch.manual_seed(seed)
        self.actor = nn.Sequential(nn.Linear(obs_dim, self.action_dim), nn.Tanh())
        self.critic = EnsembleCritic(obs_dim, self.action_dim, config.hidden_sizes, 1, 1)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), config.actor_lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), config.critic_lr)
        self.rng = np.random.default_rng(seed)

    def networks(self):
        return {'actor': self.actor, 'critic': self.critic}

    def optimizers(self):
        return {'actor': self.actor_optimizer, 'critic': self.critic_optimizer}

    def update(self, batch: ReplaySamples):
        with torch.no_grad():
            next_q = self.critic(batch.next_obs, self.actor(batch.next_obs))[0, :, 0]
            target = batch.reward + self.config.gamma * (1.0 - batch.terminated) * next_q
        critic_loss = ((self.critic(batch.obs, batch.action)[0, :, 0] - target) ** 2).mean()
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        actor_loss = -self.critic(batch.obs, self.actor(batch.obs)).mean()
        self.actor_optimizer.zero_grad()
        actor_loss.backward(inputs=list(self.actor.parameters()))
        self.actor_optimizer.step()
        self.num_updates += 1
        return {'losses/critic': critic_loss.item(), 'losses/actor': actor_loss.item()}

    @torch.no_grad()
    def act(self, obs, explore=True, **overrides):
        obs_t = self._obs_tensor(obs)
        unit = self.actor(obs_t)[0]
        if explore:
            noise = self.rng.normal(0.0, self.config.exploration_noise, self.action_dim)
            unit = (unit + torch.from_numpy(noise.astype(np.float32))).clamp(-1.0, 1.0)
        q = float(self.critic(obs_t, unit.view(1, -1))[0, 0, 0])
        return self.scaler.to_vehicle(unit).numpy(), DecisionDiagnostics(
            cvar_mean=q, epistemic_std=0.0, ucb_score=q, aleatoric_spread=0.0,
            candidate_spread=0.0, alpha=1.0, ucb_lambda=0.0)

    @classmethod
    def estimated_parameters(cls, config, obs_dim, action_dim):
        return mlp_parameters([obs_dim, action_dim]) + mlp_parameters(
            [obs_dim + action_dim, *config.hidden_sizes, 1])

    def decision_graph(self):
        noise = [NoiseInput('action_noise', self.action_dim, ACTION_NOISE,
                            self.config.exploration_noise)]
        return DecisionGraph(ToyDecision(self), (torch.zeros(self.obs_dim),
                                                 torch.zeros(self.action_dim)),
                             ['observation', 'action_noise'], noise, {})


TOY = AlgorithmSpec('toy', 'a linear actor with one critic (a test)', ToyConfig, ToyConfig,
                    f'{__name__}:ToyAgent')


def reference_command(checkpoint: dict, obs) -> np.ndarray:
    """Return the deployed command, tanh(W s + b) scaled to the bounds, from the saved weights."""
    weights = checkpoint['weights']['actor']
    w, b = weights['0.weight'].double().numpy(), weights['0.bias'].double().numpy()
    unit = np.tanh(w @ np.asarray(obs, np.float64) + b)
    low, high = np.array(checkpoint['action_low']), np.array(checkpoint['action_high'])
    return (low + high) / 2 + unit * (high - low) / 2


@pytest.fixture(scope='module')
def registered():
    """Register the toy for this module's tests only (the registry is the process's)."""
    register_algorithm(TOY)
    yield TOY
    REGISTRY.pop(TOY.name)


@pytest.fixture(scope='module')
def trained(registered, tmp_path_factory):
    """Train the toy for one lander episode and save it -> (checkpoint path, its contents)."""
    agent = make_agent('toy', OBS_DIM, LOW, HIGH, ToyConfig(), seed=3)
    record = run_episode(WindyLunarLander('variable'), agent, explore=True, learn=True, seed=11)
    assert agent.num_updates == record.steps - ToyConfig.learning_starts + 1
    path = tmp_path_factory.mktemp('toy') / 'toy.pt'
    save_checkpoint(path, agent, {'seed': 3})
    return path, read_checkpoint(path)


def test_a_toy_checkpoint_is_sized_by_its_own_estimate(trained):
    _, saved = trained
    agent = make_agent('toy', OBS_DIM, LOW, HIGH, ToyConfig())
    assert agent.estimated_parameters(ToyConfig(), OBS_DIM, 2) == agent.parameter_count() == \
        saved['parameter_count'] == (8 * 2 + 2) + (10 * 16 + 16) + (16 + 1)
    validate_checkpoint(saved)
    huge = {**saved, 'config': {**saved['config'], 'hidden_sizes': [4096] * 8}}
    huge.pop('digest')
    with pytest.raises(ValueError, match='parameters, beyond'):
        validate_checkpoint(huge)


def test_the_policy_runtime_flies_a_toy_checkpoint(trained):
    path, saved = trained
    loaded = load_policy(str(path), 'toy', OBS_DIM, LOW, HIGH, seed=0)
    assert loaded.agent.algorithm == 'toy' and not loaded.untrained
    runtime = PolicyRuntime(loaded.agent, loaded.version, checkpoint_decision_settings(
        loaded.agent), epistemic_warn_threshold=1.0, updates=loaded.updates)
    for obs in np.random.default_rng(0).normal(size=(20, OBS_DIM)):
        command, diagnostics = runtime.decide(obs, now=0.0)
        np.testing.assert_allclose(command, reference_command(saved, obs), atol=1e-5)
        assert np.isfinite(diagnostics.cvar_mean) and diagnostics.epistemic_std == 0.0
    assert runtime.decisions == 20 and runtime.bad_commands == 0


def test_a_toy_exports_to_onnx_and_the_onnx_backend_flies_it(trained, tmp_path):
    pytest.importorskip('onnxruntime')
    from policies.files.checkpoint import agent_from_checkpoint
    from policies.files.export import export_onnx
    path, saved = trained
    onnx_path = tmp_path / 'toy.onnx'
    export_onnx(agent_from_checkpoint(saved), onnx_path, weights_version=4)
    loaded = load_policy(str(onnx_path), 'toy', OBS_DIM, LOW, HIGH, seed=0, backend='onnx')
    policy = loaded.agent
    assert (policy.algorithm, loaded.version, policy.parameter_count()) == \
        ('toy', 4, saved['parameter_count'])
    observations = np.random.default_rng(1).normal(size=(20, OBS_DIM)).astype(np.float32)
    for obs in observations:
        command, _ = policy.act(obs, explore=False)
        np.testing.assert_allclose(command, reference_command(saved, obs), atol=1e-5)
    # exploring, the backend draws the action noise the graph declared: N(0, 0.3) per axis
    explored = np.array([policy.act(observations[0], explore=True)[0] for _ in range(400)])
    unclipped = np.abs(reference_command(saved, observations[0])) < 0.1
    spread = explored.std(axis=0)[unclipped]
    assert np.all((spread > 0.25) & (spread < 0.35)), explored.std(axis=0)


def test_evaluate_scores_a_toy_checkpoint(trained, tmp_path, capsys):
    path, _ = trained
    output = tmp_path / 'evaluation.json'
    assert evaluate.main([str(path), '--episodes', '2', '--extreme-episodes', '1',
                          '--output', str(output)]) == 0
    result = json.loads(output.read_text())
    assert result['algorithm'] == 'toy'
    assert len(result['episodes']['variable']) == 2 and len(result['episodes']['extreme']) == 1
    assert 'Variable landing conditions (toy, 2 episodes)' in capsys.readouterr().out


def test_train_the_nodes_and_the_parameter_docs_offer_a_registered_toy(registered, tmp_path):
    """Registered here alone, the toy reaches `train --algorithm`, the nodes and the docs."""
    from ua2mdc_ros.nodes import policy_node, trainer_node
    from ua2mdc_ros.tools import parameter_docs, train
    out = tmp_path / 'toy_run'
    assert train.main(['--algorithm', 'toy', '--episodes', '2', '--seed', '5',
                       '--output-dir', str(out), '--validate-every', '0',
                       '--learning-starts', '32']) == 0
    saved = read_checkpoint(out / 'final.pt')
    assert saved['algorithm'] == 'toy' and saved['config']['learning_starts'] == 32
    assert len((out / 'episodes.csv').read_text().splitlines()) == 1 + 2
    for node in (policy_node, trainer_node):
        algorithm = next(p for p in node.PARAMETERS if p.name == 'algorithm')
        assert 'toy' in algorithm.options and algorithm.check('toy') == 'toy'
        with pytest.raises(ValueError, match='must be one of ua2mdc, td3, ddpg, toy'):
            algorithm.check('nope')
    table = parameter_docs.readme_table(parameter_docs.node_specs())
    assert 'ua2mdc \\| td3 \\| ddpg \\| toy' in table
