# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Risk-conditioned UA2-MDC: alpha is an input, drawn per sample in training, the dial at run time.

Checked against the definitions: per-sample CVaR against the scalar CVaR of each sample; the
levels a update draws against their distribution; the inputs the critics and the target actor
see against the levels drawn; the decision at two alphas against each other and against a
fixed-alpha agent, whose noise-free action cannot depend on alpha.
"""

import numpy as np
from policies import make_agent
from policies.buffer import ReplaySamples
from policies.config import UA2MDCConfig
from policies.files.checkpoint import agent_from_checkpoint, checkpoint_dict, estimated_parameters
from policies.losses import cvar_from_quantiles
import pytest
import torch

LOW, HIGH = [-1.0, -1.0], [1.0, 1.0]
SMALL = {'hidden_sizes': (32, 32), 'num_quantiles': 8, 'batch_size': 16, 'buffer_size': 1000,
         'learning_starts': 16}


def agent(risk_conditioned=True, **overrides):
    config = UA2MDCConfig(**{**SMALL, 'risk_conditioned': risk_conditioned, **overrides})
    return make_agent('ua2mdc', 8, LOW, HIGH, config, seed=0)


def batch(k=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return ReplaySamples(
        obs=torch.randn(k, 8, generator=g), action=torch.rand(k, 2, generator=g) * 2 - 1,
        reward=torch.randn(k, generator=g), next_obs=torch.randn(k, 8, generator=g),
        terminated=torch.zeros(k), mask=torch.ones(k, 5))


def test_per_sample_cvar_is_each_samples_own_cvar():
    quantiles = torch.randn(5, 7, 8).sort(dim=-1).values
    levels = torch.tensor([0.05, 0.1, 0.125, 0.3, 0.5, 0.9, 1.0])
    per_sample = cvar_from_quantiles(quantiles, levels)
    for k, level in enumerate(levels.tolist()):
        assert torch.allclose(per_sample[:, k], cvar_from_quantiles(quantiles[:, k], level),
                              atol=1e-6)
    with pytest.raises(ValueError):
        cvar_from_quantiles(quantiles, torch.zeros(7))


def test_levels_are_uniform_on_alpha_min_to_one():
    levels = agent(risk_alpha_min=0.2).sample_risk_levels(20_000).numpy()
    assert levels.min() >= 0.2 and levels.max() <= 1.0
    # Uniform[0.2, 1]: mean 0.6, variance 0.8^2 / 12
    assert abs(levels.mean() - 0.6) < 0.01 and abs(levels.var() - 0.64 / 12) < 0.003


def test_critics_and_target_actor_see_each_samples_own_level(monkeypatch):
    a = agent()
    seen = {}

    def spy(name, module):
        forward = module.forward
        monkeypatch.setattr(module, 'forward',
                            lambda x, *rest: (seen.setdefault(name, x), forward(x, *rest))[1])
    spy('actor_target', a.actor_target)
    spy('critic_target', a.critic_target)
    spy('critic', a.critic)
    levels = a.sample_risk_levels(16)
    b = batch()
    a.critic_loss(b, levels)
    assert torch.equal(seen['actor_target'][:, -1], levels)
    assert torch.equal(seen['critic_target'][:, 8], levels)      # (s', alpha, a')
    assert torch.equal(seen['critic'][:, 8], levels)             # (s, alpha, a)
    assert torch.equal(seen['critic'][:, :8], b.obs)


def test_the_dial_changes_the_action_only_when_risk_conditioned():
    torch.manual_seed(0)
    obs = np.linspace(-1, 1, 8).astype(np.float32)
    conditioned, fixed = agent(True), agent(False)
    low, _ = conditioned.act(obs, explore=False, alpha=0.05, num_candidates=1)
    high, terms = conditioned.act(obs, explore=False, alpha=1.0, num_candidates=1)
    assert np.abs(low - high).max() > 1e-4 and terms.alpha == 1.0
    again, _ = conditioned.act(obs, explore=False, alpha=0.05, num_candidates=1)
    assert np.array_equal(low, again)                  # the noise-free action: deterministic
    a, _ = fixed.act(obs, explore=False, alpha=0.05, num_candidates=1)
    b, _ = fixed.act(obs, explore=False, alpha=1.0, num_candidates=1)
    assert np.array_equal(a, b)                         # a fixed-alpha actor ignores the dial


def test_a_risk_conditioned_agent_learns_and_round_trips_through_a_checkpoint():
    a = agent()
    rng = np.random.default_rng(0)
    from policies import Transition
    for _ in range(64):
        a.store(Transition(rng.normal(size=8).astype(np.float32),
                           rng.uniform(-1, 1, 2).astype(np.float32), float(rng.normal()),
                           rng.normal(size=8).astype(np.float32), False, False))
        a.train_step()
    assert a.num_updates > 0 and a.skipped_updates == 0
    assert a.parameter_count() == estimated_parameters('ua2mdc', a.config, 8, 2) // 2
    copy = agent_from_checkpoint(checkpoint_dict(a))
    obs = np.zeros(8, np.float32)
    for alpha in (0.1, 0.7):
        assert np.array_equal(copy.act(obs, explore=False, alpha=alpha, num_candidates=1)[0],
                              a.act(obs, explore=False, alpha=alpha, num_candidates=1)[0])


def test_the_exported_graph_takes_alpha_into_the_networks(tmp_path):
    pytest.importorskip('onnxruntime')
    from policies.files.export import export_onnx
    from ua2mdc_ros.runtime.onnx_policy import OnnxPolicy
    torch.manual_seed(0)
    a = agent()
    export_onnx(a, tmp_path / 'policy.onnx')
    policy = OnnxPolicy(tmp_path / 'policy.onnx')
    obs = np.linspace(-1, 1, 8).astype(np.float32)
    for alpha in (0.05, 0.5, 1.0):
        expected, _ = a.act(obs, explore=False, alpha=alpha, num_candidates=1)
        got, terms = policy.act(obs, explore=False, alpha=alpha, num_candidates=1)
        assert np.abs(got - expected).max() <= 1e-5 and terms.alpha == pytest.approx(alpha)
