# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A risk-aware decision's settings, resolved in one place for the torch and the ONNX backends.

UA2-MDC decides with a CVaR level alpha, a lambda (ucb_lambda while exploring, deploy_lambda
when deployed) and a number of candidates. Each defaults to the policy's configuration and may
be overridden per decision (the policy node's run-time parameters, evaluate's flags). Torch-free.
"""

import math
from typing import NamedTuple, Optional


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
        ucb_lambda = setting('ucb_lambda') if explore else setting('deploy_lambda')
    num = int(setting('num_candidates') if num_candidates is None else num_candidates)
    check_decision_inputs(alpha, float(ucb_lambda), num)
    return DecisionInputs(alpha, float(ucb_lambda), num)
