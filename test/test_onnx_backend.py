# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The decision exported as one ONNX graph, run by onnxruntime, against the torch backend.

The referee is the same decision evaluated in float64. Float32 implementations round
differently, and on N(0, 1) observations (far outside the lander's states for some inputs) the
noisy actor amplifies rounding: measured over the 2,000 decisions of the first test, commands
lie within 1.1e-5 (torch) and 1.7e-5 (onnx) of float64, medians 4e-8 and 8e-8, and within
2.7e-5 of each other; the uncertainty terms within 4e-7 relative to the size of the quantiles
they are made of. So each backend is held to the float64 decision and the two to each other
at 5e-5 for the command and 1e-5 (relative to that size) for the terms. A command is compared
only where the best candidate does not tie: a tie (a distinct action whose float64 score lies
within 1e-3 of the best) may go either way by rounding, and is counted.
"""

import copy
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip('onnxruntime')
pytest.importorskip('onnx')

from policies.decisions import draw_noise  # noqa: E402, I100 -- after importorskip
from policies.files.checkpoint import load_agent, make_agent  # noqa: E402
from policies.files.export import export_onnx  # noqa: E402
from policies.networks import NoisyLinear  # noqa: E402
from policies.ua2mdc import UA2MDCDecision  # noqa: E402
import torch  # noqa: E402
from ua2mdc_ros.runtime.learner import Learner  # noqa: E402
from ua2mdc_ros.runtime.onnx_policy import OnnxPolicy  # noqa: E402
from ua2mdc_ros.runtime.policy_loading import DecisionSettings, load_policy  # noqa: E402
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / 'models' / 'ua2mdc_lander.pt'
TIE_GAP = 1e-3       # float64 scores of the two best candidates closer than this: a tie
COMMAND_TOLERANCE = 5e-5


def close(a, b, rtol, scale=1.0):
    """
    Check |a - b| <= rtol * max(1, |b|, scale), elementwise.

    scale: the magnitude of what was summed to make b (a mean CVaR near 0 of quantiles near 300
    carries their rounding).
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return bool(np.all(np.abs(a - b) <= rtol * np.maximum(max(1.0, scale), np.abs(b))))


@pytest.fixture(scope='module')
def shipped(tmp_path_factory):
    agent = load_agent(SHIPPED)
    path = tmp_path_factory.mktemp('onnx') / 'policy.onnx'
    export_onnx(agent, path)
    return agent, OnnxPolicy(path)


class NoiseRecorder:
    """Records the parameter noise that torch's NoisyActor draws, in draw order."""

    def __init__(self, monkeypatch):
        self.draws = []
        original = NoisyLinear.scaled_noise

        def recording(shape):
            noise = original(shape)
            self.draws.append(noise)
            return noise
        monkeypatch.setattr(NoisyLinear, 'scaled_noise', staticmethod(recording))

    def feed(self, policy, explore):
        """Return the recorded draws as the graph's noise inputs (zero row 0 in deployment)."""
        feed = {}
        for index, (name, width, *_) in enumerate(policy.noise_inputs):
            # no draws: deployment with one candidate, the noise-free action alone
            rows = self.draws[index][:, 0, :].numpy() if self.draws else \
                np.zeros((0, width), np.float32)
            if not explore:
                rows = np.concatenate([np.zeros((1, width), np.float32), rows])
            feed[name] = rows
        return feed


@pytest.mark.slow
def test_onnx_decision_equals_torch_decision_on_1000_observations(shipped, monkeypatch):
    agent, policy = shipped
    reference = UA2MDCDecision(copy.deepcopy(agent)).double()
    recorder = NoiseRecorder(monkeypatch)
    torch.manual_seed(0)
    rng = np.random.default_rng(2026)
    ties = compared = 0
    alpha = agent.config.cvar_alpha   # the shipped policy's own level and lambdas
    for obs in rng.normal(size=(1000, 8)).astype(np.float32):
        for explore in (True, False):
            recorder.draws.clear()
            lam = agent.config.ucb_lambda if explore else agent.config.deploy_lambda
            torch_command, torch_terms = agent.act(obs, explore=explore)
            feed = recorder.feed(policy, explore)
            onnx_command, onnx_terms = policy.act(obs, explore=explore, noise=feed)
            for command in (torch_command, onnx_command):    # never a hair beyond the bounds
                assert np.all(command >= agent.action_low) and np.all(command <= agent.action_high)
            with torch.no_grad():
                ref = [t.numpy() for t in reference(
                    torch.from_numpy(obs).double(), torch.tensor(alpha, dtype=torch.float64),
                    torch.tensor(lam, dtype=torch.float64),
                    *(torch.from_numpy(feed[n.name]).double() for n in policy.noise_inputs))]
            tie, scale = tie_and_scale(reference, feed, obs, alpha, lam)
            assert (onnx_terms.alpha, onnx_terms.ucb_lambda) == \
                (torch_terms.alpha, torch_terms.ucb_lambda)
            if tie:
                # either tied candidate may win: the winning score is all that must agree
                ties += 1
                assert abs(onnx_terms.ucb_score - ref[3]) <= TIE_GAP + 1e-5 * scale
                assert abs(torch_terms.ucb_score - ref[3]) <= TIE_GAP + 1e-5 * scale
                continue
            compared += 1
            for index in range(5):  # the uncertainty terms of the chosen candidate
                assert close(onnx_terms[index], ref[index + 1], 1e-5, scale)
                assert close(torch_terms[index], onnx_terms[index], 1e-5, scale)
            assert np.abs(onnx_command - ref[0]).max() <= COMMAND_TOLERANCE
            assert np.abs(torch_command - ref[0]).max() <= COMMAND_TOLERANCE
            assert np.abs(torch_command - onnx_command).max() <= COMMAND_TOLERANCE
    # the comparison covers most decisions: on N(0, 1) observations many candidates saturate
    # at the bounds (measured for torch seeds 0-2: 271-286 ties of 2,000 for the shipped
    # alpha = 0.1 policy, 122-142 for the alpha = 0.25 policy shipped before it)
    assert ties <= 0.2 * (ties + compared)


def tie_and_scale(reference, feed, obs, alpha, lam):
    """
    Float64.

    Whether the best candidate ties (another candidate of a distinct action, more than 1e-5 away,
    scores within TIE_GAP of it), and the largest |quantile| of the candidates (the scale of the
    sums behind each term).
    """
    with torch.no_grad():
        module = reference
        x = torch.from_numpy(obs).double().view(1, -1)
        last = len(module.actor.layers) - 1
        for index, layer in enumerate(module.actor.layers):
            eps_in = torch.from_numpy(feed[f'noise_in_{index}']).double()
            eps_out = torch.from_numpy(feed[f'noise_out_{index}']).double()
            x = x @ layer.weight_mu.t() + layer.bias_mu + \
                ((x * eps_in) @ layer.weight_sigma.t() + layer.bias_sigma) * eps_out
            x = torch.tanh(x) if index == last else torch.relu(x)
        obs_t = torch.from_numpy(obs).double().view(1, -1).expand(x.shape[0], -1)
        quantiles = module.critic(obs_t, x)
        cvar = lower_tail_mean(quantiles, alpha)
        score = cvar.mean(0) + lam * cvar.std(0, correction=0)
        best = int(torch.argmax(score))
        near = score >= score[best] - TIE_GAP
        tie = bool((x[near] - x[best]).abs().max() > 1e-5)
    return tie, float(quantiles.abs().max())


def lower_tail_mean(quantiles, alpha):
    """
    Return CVaR_alpha of (..., N) quantiles, the mean of the lowest alpha * N of them.

    Quantile i is the value on [(i-1)/N, i/N); the last one counted is weighed by the part of
    its interval below alpha.
    """
    reach = alpha * quantiles.shape[-1]
    whole = int(np.floor(reach))
    total = quantiles[..., :whole].sum(dim=-1)
    if reach > whole:
        total = total + (reach - whole) * quantiles[..., whole]
    return total / reach


def test_alpha_lambda_and_candidate_count_reach_the_graph(shipped, monkeypatch):
    agent, policy = shipped
    recorder = NoiseRecorder(monkeypatch)
    torch.manual_seed(1)
    obs = np.array([0.1, 1.2, -0.3, -0.4, 0.05, 0.0, 0.0, 0.0], np.float32)
    for alpha, lam, count in ((0.1, -1.0, 3), (1.0, 0.5, 1), (0.5, 0.0, 8)):
        recorder.draws.clear()
        torch_command, torch_terms = agent.act(obs, explore=False, alpha=alpha, ucb_lambda=lam,
                                               num_candidates=count)
        onnx_command, onnx_terms = policy.act(obs, explore=False, alpha=alpha, ucb_lambda=lam,
                                              num_candidates=count,
                                              noise=recorder.feed(policy, False))
        assert np.abs(torch_command - onnx_command).max() <= COMMAND_TOLERANCE
        assert close(onnx_terms[:5], torch_terms[:5], 1e-5, 300.0)
        assert onnx_terms.alpha == pytest.approx(alpha) and onnx_terms.ucb_lambda == lam


@pytest.mark.parametrize('algorithm', ['td3', 'ddpg'])
def test_td3_and_ddpg_export_actor_and_critics(tmp_path, algorithm):
    torch.manual_seed(0)
    agent = make_agent(algorithm, 5, [0.0, -2.0], [1.0, 2.0])
    export_onnx(agent, tmp_path / 'policy.onnx')
    policy = OnnxPolicy(tmp_path / 'policy.onnx')
    rng = np.random.default_rng(0)
    for obs in rng.normal(size=(200, 5)).astype(np.float32):
        noise = rng.normal(0, 0.1, 2).astype(np.float32)
        with torch.no_grad():
            unit = (agent.actor(torch.from_numpy(obs).view(1, -1))[0] +
                    torch.from_numpy(noise)).clamp(-1, 1)
            q = agent.critic(torch.from_numpy(obs).view(1, -1), unit.view(1, -1))[:, 0, 0]
        command, terms = policy.act(obs, explore=True, noise={'action_noise': noise})
        assert np.abs(command - agent.scaler.to_vehicle(unit).numpy()).max() <= 1e-5
        assert close([terms.cvar_mean, terms.epistemic_std],
                     [q.mean(), q.std(correction=0)], 1e-5)
        deploy_command, _ = agent.act(obs, explore=False)
        assert np.abs(policy.act(obs, explore=False)[0] - deploy_command).max() <= 1e-5


def test_shipped_onnx_policy_is_the_export_of_the_shipped_checkpoint(shipped):
    from policies.safety.alarm import calibration_from_metadata
    from policies.files.checkpoint import read_checkpoint
    _, fresh = shipped
    installed = OnnxPolicy(ROOT / 'models' / 'ua2mdc_lander.onnx')
    # the same crash alarm (or none) as the checkpoint it was exported from
    assert installed.alarm == calibration_from_metadata(read_checkpoint(SHIPPED).get('metadata'))
    rng = np.random.default_rng(5)
    for obs in rng.normal(size=(20, 8)).astype(np.float32):
        noise = draw_noise(fresh.rng, fresh.noise_inputs, explore=False, num_candidates=5)
        a = installed.act(obs, explore=False, noise=noise)
        b = fresh.act(obs, explore=False, noise=noise)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_shipped_onnx_crowd_is_the_export_of_the_shipped_crowd():
    """The default ONNX file decides as the default crowd file: command, who flew, alarm."""
    from policies.safety.alarm import calibration_from_metadata
    from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint
    saved = read_checkpoint(ROOT / 'models' / 'ua2mdc_crowd.pt')
    crowd = agent_from_checkpoint(saved)
    installed = OnnxPolicy(ROOT / 'models' / 'ua2mdc_crowd.onnx')
    assert installed.algorithm == 'crowd' and installed.deploy_only
    assert installed.alarm == calibration_from_metadata(saved.get('metadata'))
    import torch
    for obs in np.random.default_rng(6).normal(0.0, 0.5, size=(50, 8)).astype(np.float32):
        a, da = installed.act(obs, explore=False)
        b, db = crowd.act(obs)
        assert np.abs(a - b).max() <= 1e-5
        if da.member != db.member:   # only a tie parts them: members (near) saturated alike
            with torch.no_grad():
                actions = crowd.member_actions(torch.from_numpy(obs).view(1, -1)).numpy()
            assert np.allclose(actions[int(da.member)], actions[int(db.member)], atol=1e-5)
        assert da.member_spread == pytest.approx(db.member_spread, abs=1e-6)
        assert da.cvar_mean == pytest.approx(db.cvar_mean, rel=1e-4, abs=1e-3)


def test_onnx_runtime_refuses_trainer_weights_and_counts_them():
    policy, version = load_policy('ua2mdc_lander', 'ua2mdc', 8, [-1, -1], [1, 1], 0,
                                  backend='onnx')[:2]
    key = b'k' * 32
    runtime = PolicyRuntime(policy, version, DecisionSettings(), 50.0, key=key,
                            follow_trainer=True)
    command, _ = runtime.decide(np.zeros(8, np.float32))
    assert command.shape == (2,)
    trainer = Learner(load_agent(SHIPPED))
    trainer.agent.num_updates = 10**6
    with pytest.raises(ValueError, match='onnx backend'):
        runtime.adopt(*trainer.export_weights(key))
    assert runtime.weights_refused == 1
    with pytest.raises(ValueError, match='export'):
        load_policy('missing.onnx', 'ua2mdc', 8, [-1, -1], [1, 1], 0, backend='onnx')
    with pytest.raises(ValueError, match='observations'):
        load_policy('', 'ua2mdc', 5, [-1, -1], [1, 1], 0, backend='onnx')


@pytest.mark.parametrize('name, mode', [('ua2mdc_lander', 'explore'), ('', 'deploy')],
                         ids=['single', 'crowd'])
def test_onnx_backend_never_imports_torch(name, mode):
    script = (
        'import sys, numpy as np\n'
        'import ua2mdc_ros.nodes.policy_node\n'
        'from ua2mdc_ros.runtime.policy_loading import DecisionSettings, load_policy\n'
        'from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime\n'
        f"policy, version = load_policy('{name}', 'ua2mdc', 8, [-1, -1], [1, 1], 0, 'onnx')[:2]\n"
        f'runtime = PolicyRuntime(policy, version, DecisionSettings(mode="{mode}"), 50.0)\n'
        'runtime.decide(np.zeros(8, np.float32))\n'
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
        "print('no torch')\n")
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'no torch' in result.stdout


def test_the_crash_alarm_travels_with_the_onnx_export_and_scores_alike(tmp_path):
    """The same calibration, and so the same crash_risk for the same decision, in both backends."""
    from policies.safety.alarm import AlarmCalibration, CrashAlarm
    calibration = AlarmCalibration(weights=(1.0, 0.5, 0.1, 0.2, -0.2), bias=-1.0,
                                   feature_mean=(-3.0, -3.0, 0.0, 0.0, 0.0),
                                   feature_scale=(1.0, 1.0, 10.0, 1.0, 1.0), window=5,
                                   horizon_s=2.0, step_hz=50.0, threshold=0.2,
                                   false_alarm_rate=0.01, fitted_on='a test')
    agent = make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0])
    export_onnx(agent, tmp_path / 'plain.onnx')
    assert OnnxPolicy(tmp_path / 'plain.onnx').alarm is None
    export_onnx(agent, tmp_path / 'calibrated.onnx', alarm=calibration)
    policy = OnnxPolicy(tmp_path / 'calibrated.onnx')
    assert policy.alarm == calibration
    torch_alarm, onnx_alarm = CrashAlarm(calibration), CrashAlarm(policy.alarm)
    for obs in np.random.default_rng(1).normal(size=(10, 8)).astype(np.float32):
        _, terms = policy.act(obs, explore=False, num_candidates=1)
        _, reference = agent.act(obs, explore=False, num_candidates=1)
        onnx_risk, _ = onnx_alarm.update(terms.cvar_mean, terms.epistemic_std,
                                         terms.aleatoric_spread)
        torch_risk, _ = torch_alarm.update(reference.cvar_mean, reference.epistemic_std,
                                           reference.aleatoric_spread)
        assert onnx_risk == pytest.approx(torch_risk, rel=1e-3, abs=1e-5)
