# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A risk-aware decision's settings, resolved in one place for the torch and the ONNX backends.

UA2-MDC decides with a CVaR level alpha, a lambda (ucb_lambda while exploring, deploy_lambda
when deployed) and a number of candidates. Each defaults to the policy's configuration and may
be overridden per decision (the policy node's run-time parameters, evaluate's flags).

What a decision knew is its DecisionDiagnostics: the terms published on /ua2mdc/uncertainty
(torch-free, so a policy that runs without PyTorch reports the same fields).

An exported decision graph declares its random inputs (`NoiseInput`), and the ONNX backend draws
them here (`draw_noise`), so that backend knows kinds of noise, not algorithms. Torch-free.
"""

import math
from typing import NamedTuple, Optional

import numpy as np


class DecisionDiagnostics(NamedTuple):
    """Field order is the layout of /ua2mdc/uncertainty (see README)."""

    cvar_mean: float          # mean over critics of CVaR_alpha of the chosen action (zeta mean)
    epistemic_std: float      # std over critics of that CVaR (zeta std): epistemic uncertainty
    ucb_score: float          # cvar_mean + lambda * epistemic_std, the score that won
    aleatoric_spread: float   # std of the chosen action's return quantiles, mean over critics
    candidate_spread: float   # std of the candidate actions across candidates, mean over axes
    alpha: float              # CVaR level in force
    ucb_lambda: float         # lambda in force
    shield: float = 0.0       # 1 when the uncertainty shield made this decision (safety/shield)
    # a crowd's (policies/safety/crowd.py): its members' disagreement, the std of their actions
    # (unit scale) mean over axes, and which member's action flew (-1: the members' mean); a
    # single policy is a crowd of one, so 0 and 0
    member_spread: float = 0.0
    member: float = 0.0


class DecisionInputs(NamedTuple):
    alpha: float
    ucb_lambda: float
    num_candidates: int


def check_decision_inputs(alpha: float, ucb_lambda: float, num_candidates: int) -> None:
    """Raise ValueError for a CVaR level outside (0, 1], a non-finite lambda, no candidate."""
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f'CVaR level alpha must lie in (0, 1], got {alpha}')
    if not math.isfinite(ucb_lambda):
        raise ValueError(f'lambda must be finite, got {ucb_lambda}')
    if num_candidates < 1:
        raise ValueError(f'num_candidates must be >= 1, got {num_candidates}')


def lambda_in_force(explore: bool, ucb_lambda: float, deploy_lambda: float) -> float:
    """Return the UCB lambda a decision uses: ucb_lambda exploring, deploy_lambda deployed."""
    return ucb_lambda if explore else deploy_lambda


def resolve_decision(config, explore: bool, alpha: Optional[float] = None,
                     ucb_lambda: Optional[float] = None,
                     num_candidates: Optional[int] = None) -> DecisionInputs:
    """
    Return the decision's inputs: each override, else the configuration's value.

    config: a UA2MDCConfig or its dict (an ONNX model's metadata). The lambda in force is
    ucb_lambda while exploring and deploy_lambda when deployed.
    """
    def setting(name):
        return config[name] if isinstance(config, dict) else getattr(config, name)
    alpha = float(setting('cvar_alpha') if alpha is None else alpha)
    if ucb_lambda is None:
        ucb_lambda = lambda_in_force(explore, setting('ucb_lambda'), setting('deploy_lambda'))
    num = int(setting('num_candidates') if num_candidates is None else num_candidates)
    check_decision_inputs(alpha, float(ucb_lambda), num)
    return DecisionInputs(alpha, float(ucb_lambda), num)


# The random inputs an exported decision graph takes, by kind. The ONNX backend draws them with
# NumPy from this description, which each algorithm's graph declares (its `decision_graph()`).
CANDIDATE_NOISE = 'candidate_noise'   # (C, width): factorised parameter noise of C candidates
ACTION_NOISE = 'action_noise'         # (width,): Gaussian noise on the unit action
NOISE_KINDS = (CANDIDATE_NOISE, ACTION_NOISE)


class NoiseInput(NamedTuple):
    """One random input of a decision graph: its name, width, kind and (ACTION_NOISE) std."""

    name: str
    width: int
    kind: str
    std: float = 0.0

    @classmethod
    def from_dict(cls, values) -> 'NoiseInput':
        """Return the input described by an ONNX model's metadata (ValueError if malformed)."""
        if not isinstance(values, dict) or values.get('kind') not in NOISE_KINDS:
            raise ValueError(f'a noise input must be a mapping with a kind in {NOISE_KINDS}, got '
                             f'{values!r}; export the policy again with this version'[:300])
        noise = cls(str(values['name']), int(values['width']), values['kind'],
                    float(values.get('std', 0.0)))
        if noise.width < 1 or not math.isfinite(noise.std) or noise.std < 0.0:
            raise ValueError(f'noise input {noise.name!r}: width >= 1 and std >= 0 expected')
        return noise


def factorised_noise(rng, rows: int, width: int):
    """Return f(eps) = sign(eps) sqrt(|eps|) of standard normal eps, (rows, width) float32."""
    eps = rng.standard_normal((rows, width)).astype(np.float32)
    return np.copysign(np.sqrt(np.abs(eps)), eps)


def draw_noise(rng, inputs, explore: bool, num_candidates: int) -> dict:
    """
    Return {input name: array} for a decision graph's random inputs.

    CANDIDATE_NOISE: num_candidates factorised draws while exploring; deployed, a zero row first
    (the noise-free action of the mean weights) and num_candidates - 1 draws, as UA2MDC.act.
    ACTION_NOISE: N(0, std) while exploring, zeros deployed, as TD3.act.
    """
    feed = {}
    for noise in inputs:
        if noise.kind == CANDIDATE_NOISE:
            rows = factorised_noise(rng, num_candidates if explore else num_candidates - 1,
                                    noise.width)
            if not explore:
                rows = np.concatenate([np.zeros((1, noise.width), np.float32), rows])
        elif explore and noise.std > 0:
            rows = rng.normal(0.0, noise.std, noise.width).astype(np.float32)
        else:
            rows = np.zeros(noise.width, np.float32)
        feed[noise.name] = rows
    return feed
