# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A crowd (policies/safety/crowd.py): each rule against a NumPy computation of its own, and its file.

The references are written from the rule's statement: members' actions from each agent's own
actor, judges' quantiles and Q values from each agent's own critics, CVaR as the integral of
the quantile function over [0, alpha] (a fine grid, not the weights the crowd uses).
"""

import io
import json
import zipfile

import numpy as np
from policies import make_agent
from policies.config import TD3Config, UA2MDCConfig
from policies.files.checkpoint import checkpoint_dict, crowd_from_checkpoints, from_bytes, to_bytes
from policies.files.crowd_file import crowd_from_dict, crowd_to_dict
from policies.safety.crowd import Crowd, CrowdRule
import pytest
import torch
from ua2mdc_ros.tools.make_crowd import build_crowd, main as make_crowd_main, read_sb3_actor

OBS_DIM = 6
LOW, HIGH = [-2.0, -1.0], [2.0, 1.0]
ALPHA = 0.3


def ua2mdc(seed, **overrides):
    config = UA2MDCConfig(hidden_sizes=(16, 16), num_quantiles=8, num_critics=3, **overrides)
    torch.manual_seed(seed)    # the networks' initial weights
    return make_agent('ua2mdc', OBS_DIM, LOW, HIGH, config, seed=seed)


def td3(seed):
    torch.manual_seed(seed)
    return make_agent('td3', OBS_DIM, LOW, HIGH, TD3Config(hidden_sizes=(16, 16)), seed=seed)


def checkpoint(agent):
    return checkpoint_dict(agent)


def observations(count=20, seed=1):
    return np.random.default_rng(seed).normal(0.0, 1.0, (count, OBS_DIM)).astype(np.float32)


# -- the reference ----------------------------------------------------------------------------
def unit_action(agent, obs):
    with torch.no_grad():
        return agent.actor.mean_action(torch.from_numpy(obs).view(1, -1))[0].numpy()


def reference_cvar(quantiles, alpha):
    """
    CVaR_alpha (eq. 5): the quantile function's integral over [0, alpha], over alpha.

    Quantile i holds on [i/N, (i+1)/N): it counts for the part of that interval below alpha.
    """
    n = quantiles.shape[-1]
    i = np.arange(n)
    inside = np.clip(np.minimum((i + 1) / n, alpha) - i / n, 0.0, None)
    return quantiles.astype(np.float64) @ inside / alpha


def reference_scores(judges, kind, obs, candidates, alpha, ucb_lambda):
    """Per candidate (C,): the rule's score, and the value it reports."""
    with torch.no_grad():
        outputs = [judge.critic(torch.from_numpy(obs).view(1, -1).expand(len(candidates), -1),
                                torch.from_numpy(candidates)).numpy() for judge in judges]
    if kind == 'cvar':
        cvar = np.concatenate([reference_cvar(z, alpha) for z in outputs])   # (K, C)
        value = cvar.mean(axis=0)
        return value + ucb_lambda * cvar.std(axis=0), value
    clipped = np.stack([z[..., 0].min(axis=0) for z in outputs])             # (J, C): per judge
    value = clipped.mean(axis=0)
    return value, value


def reference_choice(rule, spread, score, tie=0.0):
    """Rule -> the candidate it flies (0 the mean, 1 + i member i); tie: a float tolerance."""
    best = 1 + int(np.argmax(score[1:]))
    if rule.name == 'judged' or (rule.name == 'gated' and spread > rule.gate and
                                 score[best] > score[0] + rule.margin + tie):
        return best
    return 0


def check_against_reference(crowd, members, judges, kind, rule):
    """Fly 20 observations; -> which members flew (-1: the mean)."""
    chose = set()
    low, high = np.array(LOW), np.array(HIGH)
    for obs in observations():
        command, diagnostics = crowd.act(obs)
        actions = np.stack([unit_action(m, obs) for m in members])
        spread = actions.std(axis=0).mean()
        candidates = np.vstack([actions.mean(axis=0), actions]).astype(np.float32)
        assert diagnostics.member_spread == pytest.approx(spread, abs=1e-6)
        flown = int(diagnostics.member) + 1
        if judges:
            score, value = reference_scores(judges, kind, obs, candidates, rule.alpha,
                                            rule.ucb_lambda)
            expected = reference_choice(rule, spread, score)
            if flown != expected:     # only a float tie may part them (float32 vs float64)
                assert abs(score[flown] - score[expected]) < 1e-5 or \
                    abs(score[1:].max() - score[0] - rule.margin) < 1e-5
            assert diagnostics.cvar_mean == pytest.approx(value[flown], abs=1e-5)
        else:
            assert flown == 0
        unit = candidates[flown]
        np.testing.assert_allclose(command, low + (unit + 1.0) * 0.5 * (high - low), atol=1e-5)
        chose.add(flown - 1)
    return chose


# -- the rules --------------------------------------------------------------------------------
def test_mean_rule_flies_the_members_mean_action():
    members = [ua2mdc(0), td3(1), ua2mdc(2)]
    crowd = crowd_from_checkpoints([checkpoint(m) for m in members])
    assert check_against_reference(crowd, members, [], 'cvar', CrowdRule()) == {-1}


def test_one_member_crowd_flies_as_its_agent_deployed():
    agent = ua2mdc(3)
    crowd = crowd_from_checkpoints([checkpoint(agent)])
    for obs in observations(5):
        np.testing.assert_allclose(crowd.act(obs)[0],
                                   agent.act(obs, explore=False, num_candidates=1)[0], atol=1e-6)


@pytest.mark.parametrize('ucb_lambda', [0.0, -1.0])
def test_judged_by_cvar_picks_the_member_of_highest_eq9_score(ucb_lambda):
    members, judges = [ua2mdc(0), td3(1), td3(2)], [ua2mdc(4), ua2mdc(5)]
    rule = CrowdRule('judged', alpha=ALPHA, ucb_lambda=ucb_lambda)
    crowd = crowd_from_checkpoints([checkpoint(m) for m in members],
                                   [checkpoint(j) for j in judges], rule)
    assert crowd.num_critics == 6
    chose = check_against_reference(crowd, members, judges, 'cvar', rule)
    assert -1 not in chose and len(chose) > 1   # the judges, not a constant, decided


def test_judged_by_min_q_uses_each_judges_clipped_double_q():
    members, judges = [td3(0), td3(1), ua2mdc(2)], [td3(6), td3(7)]
    rule = CrowdRule('judged')
    crowd = crowd_from_checkpoints([checkpoint(m) for m in members],
                                   [checkpoint(j) for j in judges], rule)
    assert crowd.judge_kind == 'min_q'
    chose = check_against_reference(crowd, members, judges, 'min_q', rule)
    assert len(chose) > 1


def test_gate_and_margin_switch_between_mean_and_judges():
    members, judges = [ua2mdc(0), td3(1), td3(2)], [ua2mdc(4)]
    spreads = [np.stack([unit_action(m, obs) for m in members]).std(axis=0).mean()
               for obs in observations()]
    gate = float(np.median(spreads))      # half the decisions above, half below
    gaps = []                             # how much the best member beats the mean by
    for obs in observations():
        actions = np.stack([unit_action(m, obs) for m in members])
        candidates = np.vstack([actions.mean(axis=0), actions]).astype(np.float32)
        score = reference_scores(judges, 'cvar', obs, candidates, ALPHA, 0.0)[0]
        gaps.append(score[1:].max() - score[0])
    for margin in (0.0, float(np.mean(np.clip(gaps, 0.0, None)))):
        rule = CrowdRule('gated', alpha=ALPHA, gate=gate, margin=margin)
        crowd = crowd_from_checkpoints([checkpoint(m) for m in members],
                                       [checkpoint(j) for j in judges], rule)
        chose = check_against_reference(crowd, members, judges, 'cvar', rule)
        assert -1 in chose and len(chose) > 1
    closed = CrowdRule('gated', alpha=ALPHA, gate=float(max(spreads)) + 1.0)
    crowd = crowd_from_checkpoints([checkpoint(m) for m in members],
                                   [checkpoint(j) for j in judges], closed)
    assert check_against_reference(crowd, members, judges, 'cvar', closed) == {-1}


def test_crowd_refuses_exploring_and_decision_settings():
    crowd = crowd_from_checkpoints([checkpoint(td3(0))])
    with pytest.raises(ValueError, match='deployed only'):
        crowd.act(observations(1)[0], explore=True)
    with pytest.raises(ValueError, match='no decision settings'):
        crowd.act(observations(1)[0], alpha=0.5)


# -- building refusals ------------------------------------------------------------------------
def test_members_of_another_vehicle_are_refused():
    other = make_agent('td3', OBS_DIM, [-1.0, -1.0], [1.0, 1.0],
                       TD3Config(hidden_sizes=(16, 16)), seed=0)
    with pytest.raises(ValueError, match='another vehicle'):
        crowd_from_checkpoints([checkpoint(td3(0)), checkpoint(other)])
    longer = make_agent('td3', OBS_DIM + 1, LOW, HIGH, TD3Config(hidden_sizes=(16, 16)), seed=0)
    with pytest.raises(ValueError, match='another vehicle'):
        crowd_from_checkpoints([checkpoint(td3(0))], [checkpoint(longer)], CrowdRule('judged'))


def test_mixed_or_missing_judges_are_refused():
    members = [checkpoint(td3(0))]
    with pytest.raises(ValueError, match='one kind'):
        crowd_from_checkpoints(members, [checkpoint(td3(1)), checkpoint(ua2mdc(2))],
                               CrowdRule('judged'))
    with pytest.raises(ValueError, match='needs judges'):
        crowd_from_checkpoints(members, [], CrowdRule('gated', gate=0.1))
    wider = make_agent('td3', OBS_DIM, LOW, HIGH, TD3Config(hidden_sizes=(32, 32)), seed=0)
    with pytest.raises(ValueError, match='one architecture'):
        crowd_from_checkpoints(members + [checkpoint(wider)])


def test_risk_conditioned_member_is_refused():
    conditioned = ua2mdc(0, risk_conditioned=True)
    with pytest.raises(ValueError, match='risk-conditioned'):
        crowd_from_checkpoints([checkpoint(conditioned)])


# -- the crowd file ---------------------------------------------------------------------------
def a_crowd():
    return crowd_from_checkpoints([checkpoint(td3(0)), checkpoint(ua2mdc(1))],
                                  [checkpoint(ua2mdc(4))], CrowdRule('gated', gate=0.05))


def test_crowd_file_round_trip_flies_the_same():
    crowd = a_crowd()
    again = from_bytes(to_bytes(crowd_to_dict(crowd)))
    rebuilt = crowd_from_dict(again)
    assert rebuilt.rule == crowd.rule
    for obs in observations(5):
        a, da = crowd.act(obs)
        b, db = rebuilt.act(obs)
        np.testing.assert_array_equal(a, b)
        assert da == db


@pytest.mark.parametrize('corrupt, message', [
    (lambda d: d['tensors']['actor_weights.0'].mul_(2.0), 'digest'),
    (lambda d: d.update(num_members=99), 'members'),
    (lambda d: d.update(action_low=[float('nan'), 0.0]), 'bounds'),
    (lambda d: d['rule'].update(name='loudest'), 'rule must be one of'),
    (lambda d: d['rule'].update(shout=1.0), 'rule'),
    (lambda d: d['tensors'].pop('actor_biases.1'), 'digest|malformed'),
])
def test_corrupt_crowd_files_are_refused(corrupt, message):
    data = crowd_to_dict(a_crowd())
    corrupt(data)
    with pytest.raises(ValueError, match=message):
        from_bytes(to_bytes(data))


def test_non_finite_crowd_weights_are_refused_even_with_a_matching_digest():
    from policies.files.crowd_file import tensors_digest
    data = crowd_to_dict(a_crowd())
    data['tensors']['judge_weights.0'][0, 0, 0] = float('inf')
    data['digest'] = tensors_digest(data['tensors'])
    with pytest.raises(ValueError, match='finite'):
        from_bytes(to_bytes(data))


def test_crowd_file_with_code_is_refused():
    import pickle

    class Payload:
        def __reduce__(self):
            return (print, ('ran code from a crowd file',))
    data = {**crowd_to_dict(a_crowd()), 'metadata': Payload()}
    with pytest.raises(ValueError, match='not a readable'):
        from_bytes(pickle.dumps(data, protocol=2))


def test_exported_crowd_decides_as_torch(tmp_path):
    pytest.importorskip('onnxruntime')
    from policies.files.export import export_onnx
    from ua2mdc_ros.runtime.onnx_policy import OnnxPolicy
    crowd = a_crowd()
    export_onnx(crowd, tmp_path / 'crowd.onnx')
    onnx_crowd = OnnxPolicy(tmp_path / 'crowd.onnx')
    assert onnx_crowd.deploy_only and onnx_crowd.decision_settings == ()
    members = set()
    for obs in observations():
        a, da = crowd.act(obs)
        b, db = onnx_crowd.act(obs, explore=False)
        np.testing.assert_allclose(a, b, atol=1e-5)
        assert db.member == da.member
        assert db.member_spread == pytest.approx(da.member_spread, abs=1e-6)
        assert db.cvar_mean == pytest.approx(da.cvar_mean, abs=1e-4)
        members.add(db.member)
    assert len(members) > 1
    with pytest.raises(ValueError, match='deployed only'):
        onnx_crowd.act(observations(1)[0], explore=True)


# -- make_crowd and Stable-Baselines3 members --------------------------------------------------
def write_sb3_zip(path, layers, low, high):
    """Write an SB3 TD3 model's shape: policy.pth (a state dict), data (JSON, the Box)."""
    state = {}
    for index, (weight, bias) in enumerate(layers):
        state[f'actor.mu.{2 * index}.weight'] = weight
        state[f'actor.mu.{2 * index}.bias'] = bias
        state[f'critic.qf0.{2 * index}.weight'] = torch.zeros(1)   # not the actor: ignored
    buffer = io.BytesIO()
    torch.save(state, buffer)
    box = {'low': '[' + ' '.join(f'{v:.1f}' for v in low) + ']',
           'high': '[' + ' '.join(f'{v:.1f}' for v in high) + ']'}
    with zipfile.ZipFile(path, 'w') as archive:
        archive.writestr('policy.pth', buffer.getvalue())
        archive.writestr('data', json.dumps({'action_space': box, '_n_updates': 7}))


def sb3_layers(seed):
    g = torch.Generator().manual_seed(seed)
    sizes = [OBS_DIM, 16, 16, 2]
    return [(torch.randn(o, i, generator=g) * 0.5, torch.randn(o, generator=g) * 0.1)
            for i, o in zip(sizes[:-1], sizes[1:])]


def numpy_mlp(layers, obs):
    x = obs.astype(np.float64)
    for index, (weight, bias) in enumerate(layers):
        x = weight.numpy() @ x + bias.numpy()
        x = np.tanh(x) if index == len(layers) - 1 else np.maximum(x, 0.0)
    return x


def test_sb3_member_flies_its_actor(tmp_path):
    layers = sb3_layers(0)
    write_sb3_zip(tmp_path / 'peer.zip', layers, LOW, HIGH)
    vehicle, read = read_sb3_actor(tmp_path / 'peer.zip')
    assert vehicle['action_low'] == LOW and vehicle['obs_dim'] == OBS_DIM
    crowd = build_crowd([tmp_path / 'peer.zip'])
    for obs in observations(5):
        unit = numpy_mlp(layers, obs)
        expected = np.array(LOW) + (unit + 1.0) * 0.5 * (np.array(HIGH) - np.array(LOW))
        np.testing.assert_allclose(crowd.act(obs)[0], expected, atol=1e-5)


def test_not_an_sb3_model_is_refused(tmp_path):
    with zipfile.ZipFile(tmp_path / 'other.zip', 'w') as archive:
        archive.writestr('readme.txt', 'hello')
    with pytest.raises(ValueError, match='not a Stable-Baselines3 model'):
        read_sb3_actor(tmp_path / 'other.zip')


def test_make_crowd_writes_a_file_policy_tools_read(tmp_path, capsys):
    from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint, save_checkpoint
    paths = []
    for index, agent in enumerate([ua2mdc(0), td3(1)]):
        paths.append(tmp_path / f'm{index}.pt')
        save_checkpoint(paths[-1], agent)
    write_sb3_zip(tmp_path / 'peer.zip', sb3_layers(1), LOW, HIGH)
    code = make_crowd_main([str(tmp_path / 'crowd.pt'), '--member', str(paths[0]),
                            '--member', str(paths[1]), '--member', str(tmp_path / 'peer.zip'),
                            '--judge', str(paths[0]), '--rule', 'judged'])
    assert code == 0 and '3 members' in capsys.readouterr().out
    crowd = agent_from_checkpoint(read_checkpoint(tmp_path / 'crowd.pt'))
    assert isinstance(crowd, Crowd) and crowd.rule.name == 'judged'
    assert [s['algorithm'] for s in crowd.sources['members']] == ['ua2mdc', 'td3', 'sb3_td3']


def test_make_crowd_mistake_is_one_line(tmp_path, capsys):
    from policies.files.checkpoint import save_checkpoint
    save_checkpoint(tmp_path / 'm.pt', td3(0))
    code = make_crowd_main([str(tmp_path / 'crowd.pt'), '--member', str(tmp_path / 'm.pt'),
                            '--rule', 'gated'])
    err = capsys.readouterr().err.strip()
    assert code != 0 and 'needs judges' in err and len(err.splitlines()) == 1
    assert not (tmp_path / 'crowd.pt').exists()


def test_evaluate_flies_a_crowd_file_and_refuses_settings_it_does_not_take(tmp_path, capsys):
    from policies.files.checkpoint import atomic_write_bytes
    from ua2mdc_ros.tools.evaluate import main as evaluate_main
    lander = [make_agent(algorithm, 8, [-1.0, -1.0], [1.0, 1.0],
                         config(hidden_sizes=(16, 16)), seed=seed)
              for seed, (algorithm, config) in enumerate([('td3', TD3Config),
                                                          ('ua2mdc', UA2MDCConfig)])]
    crowd = crowd_from_checkpoints([checkpoint(a) for a in lander], [checkpoint(lander[1])],
                                   CrowdRule('judged'))
    atomic_write_bytes(tmp_path / 'crowd.pt', to_bytes(crowd_to_dict(crowd)))
    out = tmp_path / 'evaluation.json'
    assert evaluate_main([str(tmp_path / 'crowd.pt'), '--episodes', '1', '--extreme-episodes',
                          '1', '--output', str(out)]) == 0
    result = json.loads(out.read_text())
    assert result['variable']['episodes'] == result['extreme']['episodes'] == 1
    for flag in (['--alpha', '0.2'], ['--shield-threshold', '1.0']):
        with pytest.raises(SystemExit, match='its rule travels in its file'):
            evaluate_main([str(tmp_path / 'crowd.pt'), '--episodes', '1', *flag])
