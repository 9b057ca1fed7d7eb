# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The helpers that carry the maths, against their formulas computed in float64."""

from policies.agent import SoftUpdate
from policies.networks import ActionScaler, EnsembleLinear, NoisyLinear
import pytest
import torch
from torch import nn


def f(eps: torch.Tensor) -> torch.Tensor:
    """Compute Fortunato et al.'s noise transform, sign(x) sqrt(|x|), written plainly."""
    return eps.sign() * eps.abs().sqrt()


def noisy_layer(seed=0):
    torch.manual_seed(seed)
    layer = NoisyLinear(4, 3, sigma0=0.5)
    with torch.no_grad():   # sigma far from its constant initial value, so noise matters
        layer.weight_sigma.uniform_(0.1, 0.9)
        layer.bias_sigma.uniform_(0.1, 0.9)
    return layer


def reference(layer, x, eps_in, eps_out):
    """Y = x w^T + b, w = mu_w + sigma_w * (eps_out eps_in^T), b = mu_b + sigma_b * eps_out."""
    d = {k: v.detach().double() for k, v in layer.state_dict().items()}
    out = []
    for s in range(eps_in.shape[0]):
        w = d['weight_mu'] + d['weight_sigma'] * torch.outer(eps_out[s, 0].double(),
                                                             eps_in[s, 0].double())
        b = d['bias_mu'] + d['bias_sigma'] * eps_out[s, 0].double()
        out.append(x[s].double() @ w.T + b)
    return torch.stack(out)


def test_noisy_linear_without_noise_is_the_mean_layer():
    layer = noisy_layer()
    x = torch.randn(5, 4)
    d = {k: v.detach().double() for k, v in layer.state_dict().items()}
    expected = x.double() @ d['weight_mu'].T + d['bias_mu']
    assert torch.allclose(layer(x, None, None).double(), expected, atol=1e-6)


@pytest.mark.parametrize('draws', [1, 7])   # one draw (noisy weights formed) and several
def test_noisy_linear_factorised_noise_matches_the_formula(draws):
    layer = noisy_layer(draws)
    x = torch.randn(draws, 5, 4)
    eps_in = f(torch.randn(draws, 1, 4))
    eps_out = f(torch.randn(draws, 1, 3))
    got = layer(x, eps_in, eps_out)
    assert got.shape == (draws, 5, 3)
    assert torch.allclose(got.double(), reference(layer, x, eps_in, eps_out), atol=1e-5)
    assert not torch.allclose(got, layer(x, None, None), atol=1e-3)   # the noise acts


def test_scaled_noise_is_sign_times_root_of_a_standard_normal():
    torch.manual_seed(3)
    eps = torch.randn(10_000)
    torch.manual_seed(3)
    assert torch.allclose(NoisyLinear.scaled_noise((10_000,)), f(eps))


@pytest.mark.parametrize('shared', [True, False])
def test_ensemble_linear_is_e_independent_linear_layers(shared):
    torch.manual_seed(1)
    layer = EnsembleLinear(3, 4, 2)
    x = torch.randn(6, 4) if shared else torch.randn(3, 6, 4)
    got = layer(x)
    assert got.shape == (3, 6, 2)
    for e in range(3):
        xe = x if shared else x[e]
        expected = xe.double() @ layer.weight[e].detach().double() + \
            layer.bias[e, 0].detach().double()
        assert torch.allclose(got[e].double(), expected, atol=1e-6)
    # members are independent: a change to member 0 changes only its output
    with torch.no_grad():
        layer.weight[0] += 1.0
    changed = layer(x)
    assert not torch.allclose(changed[0], got[0]) and torch.equal(changed[1:], got[1:])


def test_action_scaler_maps_unit_actions_to_each_axis_bounds_and_back():
    scaler = ActionScaler([0.0, -2.0], [1.0, 6.0])
    unit = torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.5]])
    # a = low + (u + 1) / 2 * (high - low), per axis
    expected = torch.tensor([[0.0, -2.0], [1.0, 6.0], [0.5, 4.0]])
    assert torch.allclose(scaler.to_vehicle(unit), expected)
    assert torch.allclose(scaler.to_unit(expected), unit)
    assert scaler.to_unit(torch.tensor([[5.0, -9.0]])).tolist() == [[1.0, -1.0]]  # clamped
    for low, high in (([0.0], [0.0]), ([0.0, 1.0], [1.0]), ([0.0], [float('inf')])):
        with pytest.raises(ValueError):
            ActionScaler(low, high)


@pytest.mark.parametrize('tau', [0.005, 0.3, 1.0])
def test_soft_update_is_polyak_averaging_of_every_parameter(tau):
    torch.manual_seed(2)
    online, target = nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2)), \
        nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2))
    before = [p.detach().double().clone() for p in target.parameters()]
    SoftUpdate(target, online)(tau)
    for old, new, source in zip(before, target.parameters(), online.parameters()):
        expected = (1 - tau) * old + tau * source.detach().double()   # (1-tau) phi' + tau phi
        assert torch.allclose(new.detach().double(), expected, atol=1e-7)
