# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Validation through ROS without ROS: each side of the protocol, and all of them against `train`.

The reference is `ua2mdc_ros.tools.validation.validate`, the in-process validation that
`train --validate-every` flies: the vehicle's episodes, the policy's decisions and the trainer's
score through the protocol must give its result exactly.
"""

import csv
import dataclasses
import json

import numpy as np
from policies import make_agent
from policies.config import TD3Config, UA2MDCConfig
from policies.files.checkpoint import read_checkpoint
import pytest
from sim_bridge.bridge import make_vehicle, VehicleBridge
from sim_bridge.episode_seeds import episode_seed, VALIDATION_SEED
import torch
from ua2mdc_ros.runtime.learner import Learner
from ua2mdc_ros.runtime.policy_loading import checkpoint_decision_settings, DecisionSettings
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.runtime.validation_flights import TrainerValidation, VALIDATION_SILENCE_S
from ua2mdc_ros.runtime.validation_rule import FIELDS
from ua2mdc_ros.tools.validation import validate
from ua2mdc_ros.wire.interface import InterfaceError
from ua2mdc_ros.wire.validation_request import RequestGate, sign_request, verify_request

KEY = b'k' * 32
LOW, HIGH = [-2.0, -1.0], [2.0, 3.0]   # the point mass's


def point_mass_agent(seed=0, buffer_size=2000):
    config = TD3Config(hidden_sizes=(16,), buffer_size=buffer_size, batch_size=8,
                       learning_starts=8)
    torch.manual_seed(seed)    # the networks' initialisation draws from torch's generator
    return make_agent('td3', 5, LOW, HIGH, config, seed=seed)


def test_a_request_is_taken_once_and_only_when_signed_with_the_key():
    text = sign_request(KEY, 'validate', 7, 3, episodes=4, weights_version=12)
    assert verify_request(KEY, text) == {'request': 'validate', 'run': 7, 'id': 3,
                                         'episodes': 4, 'weights_version': 12}
    tampered = json.loads(text)
    tampered['episodes'] = 4000            # a peer's change of what the vehicle flies
    gate = RequestGate(KEY)
    for refused in (json.dumps(tampered), sign_request(b'x' * 32, 'stop', 7, 9),
                    sign_request(KEY, 'validate', 7, 4, episodes=5, weights_version=1),
                    'not json', '', '{"request": "validate"}'):
        with pytest.raises(InterfaceError):
            gate.accept(refused)
    assert gate.refused == 6
    assert gate.accept(text)['id'] == 3
    with pytest.raises(InterfaceError, match='replay'):
        gate.accept(text)                   # the same request again
    with pytest.raises(InterfaceError, match='not newer'):
        gate.accept(sign_request(KEY, 'stop', 7, 2))   # an older one of the same run
    assert gate.accept(sign_request(KEY, 'stop', 7, 4))['request'] == 'stop'
    assert gate.accept(sign_request(KEY, 'validate', 8, 1, episodes=2,
                                    weights_version=1))['run'] == 8   # a later trainer run
    assert gate.refused == 8
    with pytest.raises(InterfaceError, match='no weights key'):
        RequestGate(None).accept(text)


def fly(bridge, runtime, steps_limit=100_000, at_step=None):
    """Fly the bridge with the policy runtime as the nodes do, until it finishes."""
    events, transitions = [bridge.start_episode()], []
    runtime.note_vehicle_event(events[0])
    observation = bridge.observation
    for step in range(steps_limit):
        if at_step is not None and step == at_step[0]:
            at_step[1]()
        command, _ = runtime.decide(observation)
        output = bridge.step(command)
        transitions.append(output.transition)
        for event in output.events:
            events.append(event)
            runtime.note_vehicle_event(event)
        if output.finished:
            return events, transitions
        observation = output.observation
    raise AssertionError('the bridge never finished')


def test_a_validation_through_the_protocol_is_the_validation_train_flies():
    # UA2-MDC: its deployed decisions draw noisy candidates, seeded per validation episode
    torch.manual_seed(3)
    agent = make_agent('ua2mdc', 5, LOW, HIGH, UA2MDCConfig(
        hidden_sizes=(16,), num_quantiles=4, num_critics=2, num_candidates=3, batch_size=8,
        buffer_size=100, learning_starts=8), seed=3)
    agent.num_updates = 1            # a trainer's weights: trained, and flying version 5
    # as a policy node decides: by the settings of the weights it flies
    settings = dataclasses.replace(checkpoint_decision_settings(agent), mode='explore')
    runtime = PolicyRuntime(agent, 5, settings, 1e9)
    bridge = VehicleBridge(make_vehicle('point_mass'), seed=11, episode_limit=3,
                           validation_env=lambda scenario: make_vehicle('point_mass', scenario))
    trainer = TrainerValidation(KEY, run=7)
    request = verify_request(KEY, trainer.ask(1, '/point_mass', 6, 5, training_episode=1))
    torch.manual_seed(0)
    assert bridge.request_validation(request['id'], request['episodes'],
                                     request['weights_version'])
    assert not bridge.request_validation(2, 6, 5)    # one at a time
    events, transitions = fly(bridge, runtime)
    verdicts = [trainer.on_event('/point_mass', e) for e in events]
    verdict = [v for v in verdicts if v is not None]
    assert [v[0] for v in verdict] == ['scored']
    expected = validate(agent, 1, 6, vehicle='point_mass')
    assert verdict[0][2] == expected                  # exactly: episodes, decisions, score
    # the episodes are those of the fixed seeds, in order, and none of them is training data
    starts = [e for e in events if e['event'] == 'start' and 'validation' in e]
    assert [e['seed'] for e in starts] == \
        [episode_seed(VALIDATION_SEED + k, i) for k in (0, 1) for i in range(3)]
    assert [e['scenario'] for e in starts] == ['variable'] * 3 + ['extreme'] * 3
    trained_steps = sum(e['steps'] for e in events if e['event'] == 'end' and
                        'validation' not in e)
    assert len([t for t in transitions if t is not None]) == trained_steps == bridge.transitions
    assert runtime.validating is None and runtime.explores


def test_the_training_episodes_around_a_validation_are_those_without_it():
    def training_starts(with_validation):
        bridge = VehicleBridge(make_vehicle('point_mass'), seed=5, episode_limit=4,
                               validation_env=lambda s: make_vehicle('point_mass', s))
        runtime = PolicyRuntime(point_mass_agent(), 0, DecisionSettings(mode='explore'), 1e9)
        torch.manual_seed(1)
        # asked in the middle of the first episode: flown after it
        events, _ = fly(bridge, runtime, at_step=(
            10, lambda: with_validation and bridge.request_validation(1, 2, 0)))
        assert sum('validation' in e for e in events if e['event'] == 'end') == \
            (2 if with_validation else 0)
        return [(e['episode'], e['return']) for e in events
                if e['event'] == 'end' and 'validation' not in e]
    # the env's stream and the policy's exploring noise are both untouched by the validation
    assert training_starts(True) == training_starts(False)


def test_a_validation_that_goes_wrong_is_void_and_said_why():
    def flying(trainer, request_id=1):
        trainer.ask(request_id, '/v', 2, 9, training_episode=50, now=0.0)
        assert trainer.on_event('/v', {'event': 'start', 'validation': request_id,
                                       'validation_episodes': 2, 'weights_version': 9},
                                now=1.0) is None
    trainer = TrainerValidation(KEY, run=1)
    flying(trainer)
    assert trainer.on_event('/v', {'event': 'start', 'validation': 1, 'validation_episodes': 2,
                                   'weights_version': 9}, now=1.5) is None
    assert trainer.flight.began_at == 1.0          # its flight time counts from its first start
    trainer.on_decision('/v', 9, explore=False)
    trainer.on_decision('/v', 8, explore=True)     # a late training decision: not counted
    assert trainer.check(now=1.0 + VALIDATION_SILENCE_S - 1) is None
    kind, flight, why = trainer.check(now=2.0 + VALIDATION_SILENCE_S)
    assert kind == 'void' and 'silent' in why and flight.deployed_decisions == 1
    flying(trainer, 2)
    assert trainer.on_event('/v', {'event': 'start', 'episode': 51})[2].startswith(
        'its vehicle began a training episode')
    flying(trainer, 3)
    trainer.on_decision('/v', 8, explore=False)    # deployed, with other weights
    for index in range(2):
        verdict = trainer.on_event('/v', {'event': 'end', 'validation': 3,
                                          'validation_episode': index, 'outcome': 'landed',
                                          'success': True, 'return': 1.0})
    assert verdict[0] == 'void' and 'other weights' in verdict[2]
    flying(trainer, 4)
    assert trainer.on_event('/v', {'event': 'stop'})[2] == \
        'its vehicle stopped before the validation ended'
    assert trainer.on_event('/v', {'event': 'end', 'validation': 99}) is None
    assert trainer.status_values() == {
        'validations_requested': 4, 'validations_scored': 0, 'validations_void': 4,
        'validation_events_ignored': 1, 'validation_in_flight': 0}
    # a vehicle that took no request: void after its next training episodes
    trainer.ask(5, '/v', 2, 9, training_episode=60, now=0.0)
    verdicts = [trainer.on_event('/v', {'event': 'start'}) for _ in range(3)]
    assert verdicts[:2] == [None, None] and 'without flying it' in verdicts[2][2]


def score(crashes, successes, mean_return=0.0):
    return {'crashes': crashes, 'successes': successes, 'mean_return': mean_return}


def test_the_learner_keeps_best_pt_by_validation_and_resumes_it_exactly(tmp_path):
    agent = point_mass_agent(seed=2)
    learner = Learner(agent, 1.0, tmp_path, validate_every=2, validation_episodes=4)
    rng = np.random.default_rng(0)

    def train_episode(crashed=False):
        from policies.buffer import Transition
        learner.store(Transition(rng.normal(size=5), rng.uniform(LOW, HIGH), 0.0,
                                 rng.normal(size=5), False, False) for _ in range(10))
        learner.run_owed_updates(3)     # behind, as a paced learner may be
        learner.end_episode(crashed, False)
    train_episode()
    assert not learner.validation_due(can_validate=True)       # episode 1 of every 2
    train_episode()
    assert not learner.validation_due(can_validate=False)      # no vehicle can fly it
    assert learner.validation_due(can_validate=True)
    request_id, episodes, at_episode, _ = learner.begin_validation(KEY)
    assert (request_id, episodes, at_episode) == (1, 4, 2) and learner.owed == 0
    under_test = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    train_episode()                                             # learning goes on meanwhile
    train_episode()
    assert not learner.validation_due(can_validate=True)       # one is being flown
    assert learner.validations_skipped == 1
    result = {'episode': 2, 'episodes_per_scenario': 2, 'variable': score(1, 1),
              'extreme': score(0, 2)}
    row = learner.finish_validation(1, result)
    assert row['best'] == 1 and row['safe'] == 0
    best = read_checkpoint(tmp_path / 'best.pt')
    for name, value in under_test.items():   # the weights under test, not those of now
        assert torch.equal(best['weights']['actor'][name], value)
    assert 'validation after training episode 2' in best['metadata']['best_by']
    for _ in range(2):
        train_episode()
    learner.begin_validation(KEY)
    learner.finish_validation(2, {**result, 'episode': 6, 'variable': score(2, 0)})  # worse
    assert torch.equal(read_checkpoint(tmp_path / 'best.pt')['weights']['actor'][name], value)
    for _ in range(2):
        train_episode()
    learner.begin_validation(KEY)
    assert learner.finish_validation(3, None) is None           # void: nothing kept
    with (tmp_path / 'validation.csv').open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == FIELDS and [r['episode'] for r in rows] == ['2', '6']
    # the weaker rule never writes best.pt once a validation is scored
    for _ in range(120):
        learner.end_episode(False, True)
    assert 'validation after' in read_checkpoint(tmp_path / 'best.pt')['metadata']['best_by']
    learner.save()
    resumed = Learner.resume(tmp_path, 1.0, validate_every=2, validation_episodes=4)
    assert resumed.validation.state_dict() == learner.validation.state_dict()
    assert resumed.validations == 3 and resumed.training_window.episodes == 128
    resumed.begin_validation(KEY)
    resumed.finish_validation(4, {**result, 'episode': 130})
    with (tmp_path / 'validation.csv').open() as f:
        assert [r['episode'] for r in csv.DictReader(f)] == ['2', '6', '130']


def test_a_following_policy_flies_its_trainers_decision_settings_unless_set():
    runtime = PolicyRuntime(point_mass_agent(), 0, DecisionSettings(mode='explore'), 1e9,
                            key=KEY, follow_trainer=True)
    runtime.settings_from_weights = {'alpha', 'ucb_lambda'}
    runtime.settings.ucb_lambda = 0.5    # what the operator set stays ...
    runtime.settings_from_weights.discard('ucb_lambda')
    from ua2mdc_ros.runtime.weights_rule import PreparedWeights
    from ua2mdc_ros.wire.weights_auth import WeightsVersion
    trained = make_agent('ua2mdc', 5, LOW, HIGH, UA2MDCConfig(cvar_alpha=0.1, ucb_lambda=2.0))
    runtime.install(PreparedWeights(trained, WeightsVersion(7, 1), 1))
    assert runtime.settings.alpha == 0.1 == checkpoint_decision_settings(trained).alpha
    assert runtime.settings.ucb_lambda == 0.5    # ... the trainer's 2.0 does not replace it
