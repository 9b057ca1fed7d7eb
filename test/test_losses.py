# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Quantile Huber loss and CVaR against independent references.

Scalar loops of eq. (2)-(5) and a brute-force integral of the quantile function.
"""

import math

from policies import losses
from policies.losses import (cvar_from_quantiles, cvar_weights, quantile_huber_loss,
                             quantile_midpoints)
import pytest
import torch


@pytest.fixture(params=['compiled', 'eager'])
def loss_path(request):
    """Run a test through both ways the loss can run: torch.compile'd and eager."""
    was = losses._fused.enabled
    losses.set_compiled(request.param == 'compiled')
    yield request.param
    losses.set_compiled(was)


def scalar_huber(u, kappa):
    return 0.5 * u * u if abs(u) <= kappa else kappa * (abs(u) - 0.5 * kappa)


def scalar_qr_loss(pred, target, kappa):
    """Eq. (2) for one sample, written as the paper's double sum with plain floats."""
    n = len(pred)
    total = 0.0
    for i in range(n):
        tau_hat_i = (2 * (i + 1) - 1) / (2 * n)
        inner = 0.0
        for j in range(len(target)):
            u = target[j] - pred[i]
            inner += abs(tau_hat_i - (1.0 if u < 0 else 0.0)) * scalar_huber(u, kappa)
        total += inner / len(target)
    return total


def test_tau_hat_midpoints():
    assert quantile_midpoints(4).tolist() == [0.125, 0.375, 0.625, 0.875]


@pytest.mark.parametrize('kappa', [1.0, 0.3, 5.0])
def test_quantile_huber_loss_matches_scalar_formula(kappa, loss_path):
    torch.manual_seed(0)
    pred = torch.randn(3, 4, 8, dtype=torch.float64) * 2
    target = torch.randn(3, 4, 8, dtype=torch.float64) * 2
    loss = quantile_huber_loss(pred, target, quantile_midpoints(8).double(), kappa)
    assert loss.shape == (3, 4)
    for k in range(3):
        for b in range(4):
            expected = scalar_qr_loss(pred[k, b].tolist(), target[k, b].tolist(), kappa)
            assert loss[k, b].item() == pytest.approx(expected, rel=1e-10, abs=1e-12)


def test_quantile_huber_gradient_matches_autograd_of_naive_form(loss_path):
    """The hand-written backward equals autograd through a direct elementwise version."""
    torch.manual_seed(1)
    pred = torch.randn(2, 5, 6, dtype=torch.float64, requires_grad=True)
    target = torch.randn(2, 5, 6, dtype=torch.float64)
    tau = quantile_midpoints(6).double()
    upstream = torch.randn(2, 5, dtype=torch.float64)
    (quantile_huber_loss(pred, target, tau, 1.0) * upstream).sum().backward()
    fast = pred.grad.clone()

    pred.grad = None
    u = target.unsqueeze(2) - pred.unsqueeze(3)
    huber = torch.where(u.abs() <= 1.0, 0.5 * u ** 2, u.abs() - 0.5)
    weight = (tau.view(1, 1, -1, 1) - (u < 0).double()).abs()
    ((weight * huber).mean(3).sum(2) * upstream).sum().backward()
    assert torch.allclose(fast, pred.grad, atol=1e-12)


def test_quantile_huber_loss_falls_back_to_eager_when_compiling_fails(monkeypatch):
    def broken_compile(fn):
        def fails(*args):
            raise RuntimeError('no C++ compiler')
        return fails
    fused = losses._Fused()
    fused.enabled = True
    monkeypatch.setattr(torch, 'compile', broken_compile)
    monkeypatch.setattr(losses, '_fused', fused)
    pred = torch.randn(1, 2, 4, dtype=torch.float64)
    target = torch.randn(1, 2, 4, dtype=torch.float64)
    with pytest.warns(RuntimeWarning, match='no C.. compiler'):
        loss = quantile_huber_loss(pred, target, quantile_midpoints(4).double(), 1.0)
    assert not fused.enabled
    expected = scalar_qr_loss(pred[0, 1].tolist(), target[0, 1].tolist(), 1.0)
    assert loss[0, 1].item() == pytest.approx(expected, rel=1e-10)


def test_quantile_huber_loss_rejects_wrong_shapes():
    tau = quantile_midpoints(4)
    with pytest.raises(ValueError):
        quantile_huber_loss(torch.zeros(2, 4), torch.zeros(2, 4), tau)
    with pytest.raises(ValueError):
        quantile_huber_loss(torch.zeros(2, 3, 4), torch.zeros(2, 5, 4), tau)
    with pytest.raises(ValueError):
        quantile_huber_loss(torch.zeros(2, 3, 5), torch.zeros(2, 3, 5), tau)


def brute_force_cvar(sorted_quantiles, alpha, steps=200_000):
    """
    CVaR_alpha by brute-force integration of the quantile function.

    (1/alpha) * integral_0^alpha F^-1(t) dt by the midpoint rule on a fine grid, where
    F^-1 is piecewise constant: value z_i on [(i-1)/N, i/N).
    """
    n = len(sorted_quantiles)
    total = 0.0
    h = alpha / steps
    for s in range(steps):
        t = (s + 0.5) * h
        total += sorted_quantiles[min(int(t * n), n - 1)] * h
    return total / alpha


@pytest.mark.parametrize('n', [1, 4, 16, 7])
@pytest.mark.parametrize('alpha', [0.05, 0.25, 0.3, 0.5, 0.9, 1.0])
def test_cvar_matches_brute_force_integral(n, alpha):
    torch.manual_seed(n)
    quantiles = torch.sort(torch.randn(n, dtype=torch.float64) * 10).values
    got = cvar_from_quantiles(quantiles.float(), alpha).item()
    expected = brute_force_cvar(quantiles.tolist(), alpha, steps=20_000)
    assert got == pytest.approx(expected, rel=1e-4, abs=1e-3)


def test_cvar_alpha_one_is_mean_and_small_alpha_is_lowest_quantile():
    q = torch.tensor([[-3.0, 1.0, 2.0, 8.0]])
    assert cvar_from_quantiles(q, 1.0).item() == pytest.approx(2.0)
    assert cvar_from_quantiles(q, 0.25).item() == pytest.approx(-3.0)
    # alpha = 0.3: 0.25 of the width on z_1 and 0.05 on z_2 -> (0.25*-3 + 0.05*1)/0.3
    assert cvar_from_quantiles(q, 0.3).item() == pytest.approx((0.25 * -3 + 0.05 * 1) / 0.3)


def test_cvar_weights_sum_to_one_and_reject_bad_alpha():
    for alpha in (0.01, 0.25, 0.333, 1.0):
        assert math.isclose(cvar_weights(alpha, 16).sum().item(), 1.0, rel_tol=1e-6)
    for alpha in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError):
            cvar_weights(alpha, 16)


def test_an_update_after_warm_up_compiles_nothing_more(monkeypatch):
    """A trainer warms up at start so that no update, and so no stop, waits on the compiler."""
    import dataclasses

    import numpy as np
    from policies.buffer import Transition
    from policies.registry import default_config
    from policies.ua2mdc import UA2MDC
    from torch._dynamo.utils import counters
    fused = losses._Fused()
    fused.enabled = True
    monkeypatch.setattr(losses, '_fused', fused)
    config = dataclasses.replace(default_config('ua2mdc'), hidden_sizes=(16,), num_critics=2,
                                 num_quantiles=4, batch_size=8, learning_starts=8)
    agent = UA2MDC(config, 3, [-1.0], [1.0], seed=0)
    before = counters['stats']['unique_graphs']
    agent.warm_up()
    if not fused.enabled:
        pytest.skip('torch.compile is unavailable here: the loss runs eagerly')
    compiled = counters['stats']['unique_graphs']
    assert compiled > before
    rng = np.random.default_rng(0)
    for _ in range(8):
        agent.store(Transition(rng.normal(size=3), rng.uniform(-1, 1, 1), 1.0,
                               rng.normal(size=3), False, False))
    assert agent.train_step() is not None
    assert counters['stats']['unique_graphs'] == compiled
