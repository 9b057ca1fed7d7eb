# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The uncertainty shield: a conservative decision when the critics disagree about the choice.

A deployed UA2-MDC decision reports the epistemic spread of the action it chose (the std of
CVaR across critics). Where that spread exceeds `threshold`, the critics are outside what they
agree on, and the shield decides again with a conservative rule: a lower CVaR level (the
mean of the worst `alpha` of returns) and a negative lambda (candidates the critics disagree
about score lower). The threshold is calibrated from data, not set per vehicle: the `quantile`
(default 0.95) of the spreads of deployed decisions on calibration flights, stored in the
checkpoint (ua2mdc_ros/tools/calibrate_shield.py calibrates one). Not in the paper.

    action, diagnostics = ShieldedAgent(agent, Shield(threshold)).act(obs, explore=False)
"""

from dataclasses import dataclass

from policies.registry import algorithm_spec

# what a checkpoint's metadata calls the calibrated threshold
THRESHOLD_KEY = 'shield_threshold'


@dataclass(frozen=True)
class Shield:
    threshold: float            # epistemic spread above which the shield decides
    alpha: float = 0.1          # its CVaR level (never above the one in force)
    ucb_lambda: float = -1.0    # its lambda: penalise disagreement between critics

    def __post_init__(self):
        if not self.threshold >= 0.0:
            raise ValueError(f'shield threshold must be >= 0, got {self.threshold}')
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f'shield alpha must lie in (0, 1], got {self.alpha}')


def shielded_act(agent, obs, shield: Shield, explore: bool = False, **settings):
    """
    Decide as agent.act does; re-decide with the shield's rule when the spread is too high.

    Returns (action, diagnostics) with diagnostics.shield 1.0 when the shield decided. While
    exploring (training) the shield stays out of the way: exploration seeks disagreement.
    """
    action, diagnostics = agent.act(obs, explore=explore, **settings)
    if explore or diagnostics.epistemic_std <= shield.threshold:
        return action, diagnostics
    alpha = min(diagnostics.alpha, shield.alpha)
    action, diagnostics = agent.act(obs, explore=False, alpha=alpha, ucb_lambda=shield.ucb_lambda,
                                    num_candidates=settings.get('num_candidates'))
    return action, diagnostics._replace(shield=1.0)


class ShieldedAgent:
    """An agent whose deployed decisions go through a shield (for evaluate's episodes)."""

    def __init__(self, agent, shield: Shield):
        if not algorithm_spec(agent.algorithm).risk_aware:
            raise ValueError(f'the shield needs a risk-aware policy such as UA2-MDC (its CVaR '
                             f'level and lambda), not {agent.algorithm}')
        self.agent, self.shield = agent, shield

    def act(self, obs, explore: bool = False, **settings):
        return shielded_act(self.agent, obs, self.shield, explore, **settings)

    def __getattr__(self, name):   # everything else is the agent's
        return getattr(self.agent, name)
