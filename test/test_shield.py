# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The uncertainty shield engages above its threshold and not below; its threshold is calibrated.

The shielded decision is checked against the two plain decisions it is made of (the agent's
own act, with the same noise), the calibration against numpy's quantile of the spreads of the
same flights, and the policy runtime and evaluate against the rule.
"""

import json

import numpy as np
from policies import make_agent
from policies.config import UA2MDCConfig
from policies.files.checkpoint import read_checkpoint, save_checkpoint
from policies.safety.shield import Shield, shielded_act, ShieldedAgent, THRESHOLD_KEY
import pytest
import torch
from ua2mdc_ros.runtime.policy_loading import DecisionSettings
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.tools import calibrate_shield as calibration

OBS = np.linspace(-0.5, 0.5, 8).astype(np.float32)


@pytest.fixture
def agent():
    config = UA2MDCConfig(hidden_sizes=(32, 32), num_quantiles=8, buffer_size=10)
    return make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0], config, seed=0)


def plain(agent, seed, **settings):
    torch.manual_seed(seed)
    return agent.act(OBS, explore=False, **settings)


def test_below_its_threshold_the_shield_changes_nothing(agent):
    expected, terms = plain(agent, 3)
    torch.manual_seed(3)
    action, shielded = shielded_act(agent, OBS, Shield(terms.epistemic_std + 1e-6))
    assert np.array_equal(action, expected) and shielded == terms and shielded.shield == 0.0


def test_above_its_threshold_the_shield_decides_again_conservatively(agent):
    _, first = plain(agent, 3)
    torch.manual_seed(3)
    agent.act(OBS, explore=False)                 # the first decision draws its noise ...
    expected, terms = agent.act(OBS, explore=False, alpha=0.1, ucb_lambda=-1.0)   # ... then
    torch.manual_seed(3)
    action, shielded = shielded_act(agent, OBS, Shield(first.epistemic_std * 0.5))
    assert np.array_equal(action, expected)
    assert shielded == terms._replace(shield=1.0)
    assert shielded.alpha == 0.1 and shielded.ucb_lambda == -1.0


def test_the_shield_never_raises_the_cvar_level_nor_acts_while_exploring(agent):
    torch.manual_seed(0)
    _, terms = shielded_act(agent, OBS, Shield(0.0, alpha=0.5), alpha=0.05)
    assert terms.shield == 1.0 and terms.alpha == 0.05
    torch.manual_seed(0)
    _, terms = shielded_act(agent, OBS, Shield(0.0), explore=True)
    assert terms.shield == 0.0
    with pytest.raises(ValueError, match='needs a risk-aware policy'):
        ShieldedAgent(make_agent('td3', 8, [-1, -1], [1, 1]), Shield(1.0))


def test_the_runtime_counts_shielded_decisions_and_warns(agent):
    _, terms = plain(agent, 0)
    settings = DecisionSettings(shield=True, shield_threshold=terms.epistemic_std * 0.5)
    runtime = PolicyRuntime(agent, 0, settings, 1e9)
    for _ in range(3):
        _, d = runtime.decide(OBS, now=0.0)
        assert d.shield == 1.0
    assert runtime.shielded == 3
    assert runtime.health(0.1, 1.0)[0] == 'WARN' and 'shield' in runtime.health(0.1, 1.0)[1]
    runtime.settings.shield_threshold = 1e9       # ros2 param set: far above any spread
    assert runtime.decide(OBS, now=0.2)[1].shield == 0.0 and runtime.shielded == 3
    uncalibrated = PolicyRuntime(agent, 0, DecisionSettings(shield=True), 1e9)
    assert uncalibrated.decide(OBS, now=0.0)[1].shield == 0.0
    assert 'not calibrated' in uncalibrated.health(0.1, 1.0)[1]


def test_calibration_writes_the_quantile_of_its_flights_spreads(agent, tmp_path):
    path = tmp_path / 'policy.pt'
    save_checkpoint(path, agent, {'weights_version': 7})
    assert calibration.main([str(path), '--episodes', '2', '--quantile', '0.9']) == 0
    saved = read_checkpoint(path)
    spreads = calibration.calibration_spreads(agent, 2)
    assert saved['metadata'][THRESHOLD_KEY] == pytest.approx(float(np.quantile(spreads, 0.9)))
    assert saved['metadata']['weights_version'] == 7
    assert saved['metadata']['shield_calibration']['decisions'] == spreads.size > 10
    assert calibration.main([str(path), '--seed', '5000']) == 2   # an evaluation seed


def test_evaluate_flies_the_shield_and_refuses_an_uncalibrated_one(agent, tmp_path, capsys):
    from ua2mdc_ros.tools import evaluate
    path = tmp_path / 'policy.pt'
    save_checkpoint(path, agent)
    assert evaluate.main([str(path), '--episodes', '1', '--extreme-episodes', '1',
                          '--shield']) == 2
    assert 'no calibrated shield threshold' in capsys.readouterr().err
    out = tmp_path / 'shielded.json'
    assert evaluate.main([str(path), '--episodes', '1', '--extreme-episodes', '1',
                          '--shield-threshold', '0', '--output', str(out)]) == 0
    result = json.loads(out.read_text())
    assert result['shield'] == {'threshold': 0.0, 'alpha': 0.1, 'ucb_lambda': -1.0}
    assert result['variable']['shield_fraction'] == result['extreme']['shield_fraction'] == 1.0
