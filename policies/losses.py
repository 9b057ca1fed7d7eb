# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Pure loss and risk functions of UA2-MDC (paper Section III-IV).

Shape convention, used everywhere in this package and asserted here:
    quantiles: (ensemble, batch, num_quantiles)  -- E critics, B samples, N quantiles
"""

import functools
import os
import warnings

import torch


def quantile_midpoints(num_quantiles: int) -> torch.Tensor:
    """tau_hat_i = (tau_{i-1} + tau_i) / 2 = (2i - 1) / 2N for i = 1..N (Section III)."""
    if num_quantiles < 1:
        raise ValueError(f'num_quantiles must be >= 1, got {num_quantiles}')
    i = torch.arange(1, num_quantiles + 1, dtype=torch.float32)
    return (2.0 * i - 1.0) / (2.0 * num_quantiles)


def _loss_and_gradient(predicted, target, tau_hat, kappa: float):
    """
    Eq. (2)-(4) per sample, and its gradient with respect to the predicted quantiles.

    loss[k, b] = (1/N') sum_i sum_j |tau_hat_i - 1{u_ij < 0}| L_kappa(u_ij)
    grad[k, b, i] = -(1/N') sum_j |tau_hat_i - 1{u_ij < 0}| clamp(u_ij, -kappa, kappa)
    Plain elementwise tensor code over the (E, B, N, N') tensor u; `_fused` runs it compiled.
    """
    u = target.unsqueeze(-2) - predicted.unsqueeze(-1)  # u_ij = T z_j - z_i (eq. 7)
    weight = (tau_hat.view(-1, 1) - (u < 0).to(u.dtype)).abs()                  # eq. (3)
    abs_u = u.abs()
    inside = abs_u.clamp(max=kappa)
    # eq. (4): u^2 / 2 for |u| <= kappa, kappa (|u| - kappa / 2) beyond
    huber = inside * (abs_u - 0.5 * inside)
    num_targets = u.shape[-1]
    loss = (weight * huber).sum(dim=(-2, -1)) / num_targets
    # dL_kappa/du = clamp(u, -kappa, kappa), and du_ij/dz_i = -1
    grad = (weight * u.clamp(-kappa, kappa)).sum(dim=-1) / -num_targets
    return loss, grad


class _Fused:
    """
    The quantile loss and its gradient, compiled when possible.

    `_loss_and_gradient` through torch.compile, which turns its dozen elementwise passes
    over u into one loop (bench/RESULTS.md has the before/after). Compiled on first use;
    where compiling fails (no C++ compiler, say) it warns once and runs eagerly from then on.
    UA2MDC_COMPILE=0 in the environment, or `set_compiled(False)`, chooses eager throughout.
    """

    def __init__(self):
        self.enabled = os.environ.get('UA2MDC_COMPILE', '1') != '0'
        self.compiled = None

    def __call__(self, *args):
        if not self.enabled:
            return _loss_and_gradient(*args)
        if self.compiled is None:
            self.compiled = torch.compile(_loss_and_gradient)
        try:
            return self.compiled(*args)
        except Exception as error:  # compiler missing or failing: the same maths, eagerly
            warnings.warn(f'torch.compile unavailable ({type(error).__name__}: {error}); the '
                          'quantile loss runs eagerly', RuntimeWarning)
            self.enabled = False
            return _loss_and_gradient(*args)


_fused = _Fused()


def warm_up_quantile_loss(ensemble_size: int, batch_size: int, num_quantiles: int,
                          kappa: float = 1.0) -> None:
    """
    Compile the quantile loss now for (ensemble_size, batch_size, num_quantiles) quantiles.

    Compiling takes seconds, and a trainer that did it at its first update would stall there,
    a stop included: its checkpoint waits for the update. The arguments are what an update's
    autograd.Function forward sees (gradient mode off, predicted quantiles that require a
    gradient): torch.compile guards on both, and other ones would compile a second time.
    """
    shape = (ensemble_size, batch_size, num_quantiles)
    with torch.no_grad():
        _fused(torch.zeros(shape, requires_grad=True), torch.zeros(shape),
               quantile_midpoints(num_quantiles), float(kappa))


def set_compiled(enabled: bool) -> None:
    """Run the quantile loss compiled (default) or eagerly; the maths is the same."""
    _fused.enabled = bool(enabled)


class _QuantileHuberLoss(torch.autograd.Function):
    """
    Quantile Huber loss with its gradient formed in the forward pass.

    Eq. (2)-(4) with its gradient formed in the forward pass, so the backward pass is one
    multiply instead of a replay of every elementwise op on the (E, B, N, N') tensor. Written in
    the forward/setup_context form so that torch.func.vmap (a population's update) can batch it.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(predicted, target, tau_hat, kappa):
        return _fused(predicted, target, tau_hat, kappa)

    @staticmethod
    def setup_context(ctx, inputs, output):
        _, grad_predicted = output
        ctx.mark_non_differentiable(grad_predicted)
        ctx.save_for_backward(grad_predicted)

    @staticmethod
    def backward(ctx, grad_loss, _):
        (grad_predicted,) = ctx.saved_tensors
        return grad_loss.unsqueeze(-1) * grad_predicted, None, None, None


def in_float32(loss):
    """
    Run a loss in float32 even inside torch.autocast (an agent's bf16 updates).

    Autocast would run the matmul of a CVaR in bfloat16; the losses are float32 whatever the
    networks' matmuls ran in (OffPolicyAgent.update_precision). Outside autocast: the loss as
    it is, untouched.
    """
    @functools.wraps(loss)
    def float32_loss(*args, **kwargs):
        if not torch.is_autocast_enabled('cpu'):
            return loss(*args, **kwargs)
        with torch.autocast('cpu', enabled=False):
            return loss(*(a.float() if torch.is_tensor(a) and a.is_floating_point() else a
                          for a in args), **kwargs)
    return float32_loss


@in_float32
def quantile_huber_loss(
    predicted: torch.Tensor,
    target: torch.Tensor,
    tau_hat: torch.Tensor,
    kappa: float = 1.0,
) -> torch.Tensor:
    """
    Per-sample quantile regression loss of eq. (2)-(4), one value per critic and sample.

    loss[k, b] = sum_i (1/N') sum_j rho^kappa_{tau_hat_i}(target[k, b, j] - predicted[k, b, i])

    predicted: (E, B, N) quantiles z_i(s, a | phi_k); target: (E, B, N') target quantiles
    r + gamma * z_j(s', a' | phi'_k), treated as constants (no gradient flows into them).
    Returns (E, B).
    """
    if predicted.dim() != 3 or target.dim() != 3:
        raise ValueError(
            f'expected (ensemble, batch, quantiles) tensors, got {tuple(predicted.shape)} '
            f'and {tuple(target.shape)}')
    if predicted.shape[:2] != target.shape[:2]:
        raise ValueError(
            f'ensemble/batch mismatch: predicted {tuple(predicted.shape)}, '
            f'target {tuple(target.shape)}')
    if tau_hat.shape != (predicted.shape[2],):
        raise ValueError(
            f'tau_hat has shape {tuple(tau_hat.shape)}, expected ({predicted.shape[2]},)')
    if kappa <= 0:
        raise ValueError(f'kappa must be > 0, got {kappa}')
    loss, _ = _QuantileHuberLoss.apply(predicted, target.detach(), tau_hat, float(kappa))
    return loss


@functools.lru_cache(maxsize=64)
def cvar_weights(alpha: float, num_quantiles: int) -> torch.Tensor:
    """
    Weights w such that CVaR_alpha = sum_i w_i z_i for the piecewise-constant quantile function.

    The quantile function takes value z_i on [(i-1)/N, i/N). CVaR_alpha is its integral over
    [0, alpha] divided by alpha (eq. 5), so quantile i gets the length of
    [(i-1)/N, i/N) inside [0, alpha], over alpha: a fractional weight on the boundary quantile
    when alpha * N is not an integer. alpha = 1 gives the plain mean.
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f'CVaR level alpha must lie in (0, 1], got {alpha}')
    level = torch.tensor(alpha, dtype=torch.float64)
    return _cvar_weights(level, num_quantiles).to(torch.float32)  # cached: do not modify


def _cvar_weights(level: torch.Tensor, num_quantiles: int) -> torch.Tensor:
    """Return cvar_weights' w for levels (..., 1) -> (..., N), in the levels' dtype."""
    i = torch.arange(num_quantiles, dtype=level.dtype, device=level.device)
    covered = (level * num_quantiles - i).clamp(0.0, 1.0)  # in units of 1/N
    return covered / (level * num_quantiles)


@in_float32
def cvar_from_quantiles(quantiles: torch.Tensor, alpha) -> torch.Tensor:
    """
    CVaR_alpha (eq. 5) of each distribution in (..., N) quantiles -> (...).

    The quantiles are read in critic output order (output i is the tau_hat_i quantile), as
    quantile-regression critics are trained; they are not re-sorted. alpha is one level, or a
    tensor of levels that broadcasts against the leading dimensions (a risk-conditioned
    agent's level per sample: (K,) for (M, K, N) quantiles).
    """
    if not torch.is_tensor(alpha):
        weights = cvar_weights(alpha, quantiles.shape[-1]).to(quantiles.device, quantiles.dtype)
        return quantiles @ weights
    if not bool(((alpha > 0) & (alpha <= 1)).all()):
        raise ValueError('CVaR levels alpha must lie in (0, 1]')
    level = alpha.to(quantiles.device, quantiles.dtype).unsqueeze(-1)   # (..., 1)
    return (quantiles * _cvar_weights(level, quantiles.shape[-1])).sum(dim=-1)
