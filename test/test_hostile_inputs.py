# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Property tests.

Whatever arrives, decoding and validation either accept it or refuse it with the package's own
error (InterfaceError / ValueError), never with anything else, and never by allocating what a
message asks for.
"""

import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

hypothesis = pytest.importorskip('hypothesis')
from hypothesis import given, settings  # noqa: E402, I100 -- after importorskip
from hypothesis import strategies as st  # noqa: E402
from policies.config import ddpg_config, UA2MDCConfig  # noqa: E402
from policies.files.checkpoint import (agent_from_checkpoint, checkpoint_dict,  # noqa: E402
                                       estimated_parameters, from_bytes, make_agent, to_bytes,
                                       validate_checkpoint)
import torch  # noqa: E402
from ua2mdc_ros.logs.landing_log import LandingLog  # noqa: E402
from ua2mdc_ros.wire.interface import (decode_segments, decode_transition,  # noqa: E402
                                       InterfaceError, parse_episode_event)
from ua2mdc_ros.wire.weights_auth import sign_weights, verify_weights, WeightsVersion  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = UA2MDCConfig(hidden_sizes=(8,), num_quantiles=4, buffer_size=10, batch_size=4,
                     learning_starts=4)
labels = st.sampled_from(['obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated',
                          'observation', '', 'x'])
layouts = st.lists(st.tuples(labels, st.integers(-3, 12)), max_size=8)
# no subnormals: other tests flush denormals process-wide (policies.cpu), as training does
values = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32,
                            allow_subnormal=False), max_size=40)
json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_subnormal=False) | st.integers() |
    st.text(max_size=20),
    lambda children: st.lists(children, max_size=4) |
    st.dictionaries(st.text(max_size=10), children, max_size=4), max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(layouts, values)
def test_transition_decoding_accepts_or_refuses(layout, data):
    try:
        obs, action, reward, next_obs, _, _ = decode_transition(layout, data)
    except InterfaceError:
        return
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(next_obs)) and math.isfinite(reward)
    assert obs.size == next_obs.size > 0 and action.size > 0


@settings(max_examples=300, deadline=None)
@given(layouts, values)
def test_segment_decoding_accepts_or_refuses(layout, data):
    try:
        segments = decode_segments(layout, data, ['obs'])
    except InterfaceError:
        return
    assert sum(v.size for v in segments.values()) == len(data)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=200), json_values.map(json.dumps),
                 st.builds(lambda d: json.dumps({'event': 'end', **d}),
                           st.dictionaries(st.sampled_from(
                               ['outcome', 'return', 'steps', 'success', 'wind_power',
                                'turbulence_power', 'episode']), json_values, max_size=7))))
def test_episode_events_parse_or_refuse_and_the_log_takes_any_end_event(text):
    try:
        event = parse_episode_event(text)
    except InterfaceError:
        return
    assert event['event'] in ('start', 'end')
    log = LandingLog()
    line = log.on_episode(event)
    if event['event'] == 'end':
        assert line.startswith('landing ') and log.summary_line().startswith('summary of 1')


@pytest.fixture(scope='module')
def good_checkpoint():
    return checkpoint_dict(make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL),
                           {'weights_version': 3})


MUTATIONS = st.sampled_from([
    ('obs_dim', 'int'), ('action_low', 'list'), ('config', 'dict'), ('metadata', 'dict'),
    ('weights', 'dict'), ('algorithm', 'str'), ('format_version', 'int')])


@settings(max_examples=200, deadline=None)
@given(MUTATIONS, json_values, st.sampled_from(
    ['hidden_sizes', 'num_critics', 'num_quantiles', 'buffer_size', 'cvar_alpha', 'gamma']),
    json_values)
def test_checkpoint_validation_accepts_or_refuses(good_checkpoint, mutation, value, field,
                                                  config_value):
    broken = {**good_checkpoint, 'config': dict(good_checkpoint['config'])}
    broken[mutation[0]] = value
    if mutation[0] != 'config':
        broken['config'][field] = config_value
    try:
        validate_checkpoint(broken)
    except ValueError:
        return
    # accepted: then it is a checkpoint a node can fly, with a configuration that makes sense
    # (written out here, not read from the validator)
    sensible = {
        'hidden_sizes': lambda v: isinstance(v, (list, tuple)) and 1 <= len(v) <= 8 and all(
            isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096 for n in v),
        'num_critics': lambda v: type(v) is int and 1 <= v <= 64,
        'num_quantiles': lambda v: type(v) is int and 1 <= v <= 1024,
        'buffer_size': lambda v: type(v) is int and 1 <= v <= 100_000_000,
        'cvar_alpha': lambda v: type(v) in (int, float) and 0.0 < v <= 1.0,
        'gamma': lambda v: type(v) in (int, float) and 0.0 <= v <= 1.0}
    for name, ok in sensible.items():
        if name in broken['config']:
            assert ok(broken['config'][name]), (name, broken['config'][name])
    # building it either gives the checkpoint's networks or refuses it in one line: weights
    # that do not fit the configuration are found only there
    try:
        agent = agent_from_checkpoint(broken)
    except ValueError as refusal:
        assert 'tensors' in str(refusal) or 'shape' in str(refusal), refusal
        return
    assert (agent.algorithm, agent.obs_dim, agent.parameter_count()) == \
        (good_checkpoint['algorithm'], good_checkpoint['obs_dim'],
         good_checkpoint['parameter_count'])


@pytest.mark.parametrize('extra', [
    {'metadata': []}, {'metadata': {'weights_version': float('inf')}},
    {'metadata': {'weights_version': 1e12}}, {'obs_dim': 1.5}, {'obs_dim': True},
    {'action_low': [float('nan'), 0.0]}])
def test_checkpoints_that_once_killed_a_node_are_refused(good_checkpoint, extra):
    with pytest.raises(ValueError):
        from_bytes(to_bytes({**good_checkpoint, **extra}))


@pytest.mark.parametrize('change', [
    {'hidden_sizes': [40000, 40000]}, {'hidden_sizes': [1.5]}, {'hidden_sizes': 256},
    {'num_critics': 10_000}, {'buffer_size': 10**12}, {'gamma': 'high'},
    {'hidden_sizes': [4096, 4096, 4096, 4096]}])
def test_configs_asking_for_too_much_are_refused_before_allocation(good_checkpoint, change):
    broken = {**good_checkpoint, 'config': {**good_checkpoint['config'], **change}}
    with pytest.raises(ValueError):
        validate_checkpoint(broken)


@pytest.mark.parametrize('algorithm,config', [
    ('ua2mdc', SMALL), ('ua2mdc', UA2MDCConfig(hidden_sizes=(32, 16), num_critics=3)),
    ('td3', None), ('ddpg', ddpg_config(hidden_sizes=(24,)))])
def test_parameter_estimate_is_what_the_networks_hold(algorithm, config):
    agent = make_agent(algorithm, 7, [-1, -1, -1], [1, 1, 1], config)
    every = sum(p.numel() for net in agent.networks().values() for p in net.parameters())
    assert estimated_parameters(algorithm, agent.config, 7, 3) == every


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(['hmac', 'header', 'checkpoint', 'sha256']),
                          st.integers(-5, 100)), max_size=4), st.binary(max_size=200))
def test_weights_verification_refuses_whatever_is_not_signed(layout, payload):
    with pytest.raises(InterfaceError):
        verify_weights(b'k' * 32, layout, payload)


def test_signed_header_with_a_bad_version_is_refused():
    layout, payload = sign_weights(b'k' * 32, WeightsVersion(-1, 0), 0, b'')
    with pytest.raises(InterfaceError, match='integers'):
        verify_weights(b'k' * 32, layout, payload)


@pytest.mark.slow
def test_entry_points_turn_mistakes_into_one_line(tmp_path, good_checkpoint):
    bad = tmp_path / 'bad.pt'
    torch.save({**good_checkpoint, 'metadata': {'weights_version': float('inf')}}, bad)
    corrupt = tmp_path / 'corrupt.pt'
    corrupt.write_bytes(b'PK\x03\x04 not really a zip')
    modules = {'evaluate': 'ua2mdc_ros.tools.evaluate', 'export': 'ua2mdc_ros.tools.export_onnx'}
    for args in (['evaluate', str(tmp_path / 'missing.pt')], ['evaluate', str(bad)],
                 ['evaluate', str(corrupt)], ['export', str(bad), str(tmp_path / 'x.onnx')]):
        module = modules[args[0]]
        result = subprocess.run([sys.executable, '-m', module, *args[1:]], cwd=ROOT,
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 2, result.stderr
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith(f'{args[0]}: '), result.stderr


def test_resume_state_that_cannot_be_read_names_its_file(tmp_path):
    from ua2mdc_ros.tools import train
    out = tmp_path / 'run'
    out.mkdir()
    (out / 'resume.pt').write_bytes(b'garbage')
    assert train.main(['--algorithm', 'td3', '--output-dir', str(out), '--resume']) == 2


def test_weights_header_is_read_only_after_the_signature(monkeypatch):
    calls = []
    monkeypatch.setattr(json, 'loads', lambda *a, **k: calls.append(a) or {})
    layout, payload = sign_weights(b'a' * 32, WeightsVersion(1, 1), 0, b'body')
    with pytest.raises(InterfaceError, match='signature'):
        verify_weights(b'b' * 32, layout, payload)
    assert calls == []
