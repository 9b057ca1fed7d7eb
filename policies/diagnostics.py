# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
What one decision knew.

The terms published on /ua2mdc/uncertainty (torch-free, so a policy that runs without PyTorch
reports the same fields).
"""

from typing import NamedTuple


class DecisionDiagnostics(NamedTuple):
    """Field order is the layout of /ua2mdc/uncertainty (see README)."""

    cvar_mean: float          # mean over critics of CVaR_alpha of the chosen action (zeta mean)
    epistemic_std: float      # std over critics of that CVaR (zeta std): epistemic uncertainty
    ucb_score: float          # cvar_mean + lambda * epistemic_std, the score that won
    aleatoric_spread: float   # std of the chosen action's return quantiles, mean over critics
    candidate_spread: float   # std of the candidate actions across candidates, mean over axes
    alpha: float              # CVaR level in force
    ucb_lambda: float         # lambda in force
    shield: float = 0.0       # 1 when the uncertainty shield made this decision (policies/shield)
    # a crowd's (policies/crowd.py): its members' disagreement, the std of their actions (unit
    # scale) mean over axes, and which member's action flew (-1: the members' mean); a single
    # policy is a crowd of one, so 0 and 0
    member_spread: float = 0.0
    member: float = 0.0
