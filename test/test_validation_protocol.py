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
from sim_bridge.episode_seeds import episode_seed, SELECTION_SEED, VALIDATION_SEED
import torch
from ua2mdc_ros.runtime.learner import Learner
from ua2mdc_ros.runtime.policy_loading import checkpoint_decision_settings, DecisionSettings
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.runtime.validation_flights import (REQUEST_DELIVERY_S, TrainerValidation,
                                                   VALIDATION_SILENCE_S)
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
    # no seed: the validation episodes' (a request of the protocol's first form)
    assert verify_request(KEY, text) == {'request': 'validate', 'run': 7, 'id': 3,
                                         'episodes': 4, 'weights_version': 12,
                                         'seed': VALIDATION_SEED}
    assert verify_request(KEY, sign_request(KEY, 'validate', 7, 3, episodes=4, seed=8500,
                                            weights_version=12))['seed'] == 8500
    tampered = json.loads(text)
    tampered['episodes'] = 4000            # a peer's change of what the vehicle flies
    gate = RequestGate(KEY)
    for refused in (json.dumps(tampered), sign_request(b'x' * 32, 'stop', 7, 9),
                    sign_request(KEY, 'validate', 7, 4, episodes=5, weights_version=1),
                    sign_request(KEY, 'validate', 7, 4, episodes=4, weights_version=1,
                                 seed=-1),
                    sign_request(KEY, 'validate', 7, 4, episodes=4, weights_version=1,
                                 seed='8500'),
                    'not json', '', '{"request": "validate"}'):
        with pytest.raises(InterfaceError):
            gate.accept(refused)
    assert gate.refused == 8
    assert gate.accept(text)['id'] == 3
    with pytest.raises(InterfaceError, match='replay'):
        gate.accept(text)                   # the same request again
    with pytest.raises(InterfaceError, match='not newer'):
        gate.accept(sign_request(KEY, 'stop', 7, 2))   # an older one of the same run
    assert gate.accept(sign_request(KEY, 'stop', 7, 4))['request'] == 'stop'
    assert gate.accept(sign_request(KEY, 'validate', 8, 1, episodes=2,
                                    weights_version=1))['run'] == 8   # a later trainer run
    assert gate.refused == 10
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


def test_a_flight_of_other_episodes_than_asked_is_void_and_of_those_asked_is_scored():
    """The selection's episodes asked (choose_policy --vehicle): a vehicle must fly those."""
    def flight(vehicle_takes_the_seed):
        trainer = TrainerValidation(KEY, run=7)
        request = verify_request(KEY, trainer.ask(1, '/point_mass', 4, 0, training_episode=0,
                                                  seed=SELECTION_SEED))
        bridge = VehicleBridge(make_vehicle('point_mass'), seed=2, episode_limit=1,
                               validation_env=lambda s: make_vehicle('point_mass', s))
        seed = (request['seed'],) if vehicle_takes_the_seed else ()   # else: VALIDATION_SEED
        assert bridge.request_validation(request['id'], request['episodes'], 0, *seed)
        agent = point_mass_agent(seed=4)
        events, _ = fly(bridge, PolicyRuntime(agent, 0, DecisionSettings(mode='explore'), 1e9))
        verdicts = [v for v in (trainer.on_event('/point_mass', e) for e in events) if v]
        assert len(verdicts) == 1 and trainer.flight is None
        return agent, verdicts[0]
    verdict, _, why = flight(vehicle_takes_the_seed=False)[1]
    assert verdict == 'void' and why.startswith('its vehicle flies other episodes than were '
                                                'asked (episode 0: variable, seed ')
    agent, (verdict, _, score) = flight(vehicle_takes_the_seed=True)
    assert verdict == 'scored'
    assert score == validate(agent, 0, 4, seed=SELECTION_SEED, vehicle='point_mass')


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


def validation_start(request_id, index, **changes):
    """Return the start event of episode `index` of a 2-episode validation, as a vehicle's."""
    scenario, seed = [('variable', episode_seed(VALIDATION_SEED, 0)),
                      ('extreme', episode_seed(VALIDATION_SEED + 1, 0))][index]
    return {'event': 'start', 'validation': request_id, 'validation_episode': index,
            'validation_episodes': 2, 'weights_version': 9, 'scenario': scenario, 'seed': seed,
            **changes}


def test_a_validation_that_goes_wrong_is_void_and_said_why():
    def flying(trainer, request_id=1):
        trainer.ask(request_id, '/v', 2, 9, training_episode=50, now=0.0)
        assert trainer.on_event('/v', validation_start(request_id, 0), now=1.0) is None
    trainer = TrainerValidation(KEY, run=1)
    flying(trainer)
    assert trainer.on_event('/v', validation_start(1, 1), now=1.5) is None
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
    trainer.ask(5, '/v', 2, 9, training_episode=50, now=0.0)
    assert trainer.on_event('/v', validation_start(5, 1, seed=1))[2] == (
        'its vehicle flies other episodes than were asked (episode 1: extreme, seed 1; asked: '
        f"('extreme', {episode_seed(VALIDATION_SEED + 1, 0)}))")
    assert trainer.on_event('/v', {'event': 'end', 'validation': 99}) is None
    assert trainer.status_values() == {
        'validations_requested': 5, 'validations_scored': 0, 'validations_void': 5,
        'validation_events_ignored': 1, 'validation_in_flight': 0}
    # a vehicle that took no request: void after its next training episodes, once the request
    # has had REQUEST_DELIVERY_S to reach it (a vehicle's reader can match seconds late)
    trainer.ask(6, '/v', 2, 9, training_episode=60, now=0.0)
    assert [trainer.on_event('/v', {'event': 'start'}, now=t) for t in (1, 2, 3)] == [None] * 3
    assert trainer.on_event('/v', {'event': 'start'}, now=REQUEST_DELIVERY_S - 0.1) is None
    assert trainer.on_event('/v', {'event': 'start'}, now=REQUEST_DELIVERY_S)[2] == \
        'its vehicle began 5 training episodes without flying it (request lost?)'
    trainer.ask(7, '/v', 2, 9, training_episode=60, now=0.0)
    assert trainer.on_event('/v', {'event': 'start'}, now=2 * REQUEST_DELIVERY_S) is None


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


def learner_service(folder, logs, **changes):
    """Return a learner service (as the learner process runs it): a small TD3, the point mass."""
    import queue
    import threading
    from ua2mdc_ros.runtime.learner import open_learner
    from ua2mdc_ros.runtime.learner_process import LearnerService
    from ua2mdc_ros.runtime.learner_settings import learner_settings
    settings = learner_settings(
        KEY, algorithm='td3', observation_size=5, action_low=LOW, action_high=HIGH,
        config=json.dumps({'hidden_sizes': [16], 'batch_size': 8, 'learning_starts': 8}),
        buffer_size=2000, checkpoint_dir=str(folder), resume=True,
        **{'validate_every': 5, 'validation_episodes': 4, **changes})
    learner, _ = open_learner(settings, lambda level, text: logs.append(text))
    service = LearnerService(learner, settings, queue.Queue(), queue.Queue(), threading.Event())
    service.publish_weights()   # as its run() begins
    return service


def fly_training_episode(service, rng, vehicle='/v', last=False):
    """One training episode: its transitions, their updates paid, its end."""
    from policies.buffer import Transition
    service.learner.store(Transition(rng.normal(size=5), rng.uniform(LOW, HIGH), 0.0,
                                     rng.normal(size=5), False, False) for _ in range(10))
    service.learner.run_owed_updates(10)
    service.ship_and_keep()
    service.end_episode(False, False, vehicle, last)


def sent_to_node(service, logs, kinds=('weights', 'validate')):
    """Return what the service sent the node since the last look (its log lines into logs)."""
    messages = []
    while not service.outbox.empty():
        messages.append(service.outbox.get())
    logs.extend(m[2] for m in messages if m[0] == 'log')
    return [m for m in messages if m[0] in kinds]


def test_a_validation_a_stop_cuts_short_is_flown_after_the_restart_on_its_weights(tmp_path):
    """
    A trainer stopped while a validation flies asks it again after its restart.

    The restarted learner ships the weights under test again (the same signed message), asks
    the validation at the next training episode's end under its own training episode, ships
    nothing newer till it is scored, and keeps best.pt from those weights. Without validation,
    or without a vehicle that can fly it, it is given up.
    """
    import shutil
    rng = np.random.default_rng(0)
    logs = []

    def service_in(folder, **changes):
        return learner_service(folder, logs, **changes)

    def fly(service, vehicle='/v'):
        fly_training_episode(service, rng, vehicle)

    def sent(service):
        return sent_to_node(service, logs)

    first = service_in(tmp_path / 'run')
    for _ in range(5):
        fly(first)
    shipped = sent(first)
    weights, request = shipped[-2], shipped[-1]
    assert weights[0] == 'weights' and request == ('validate', 1, 4, weights[3], 5, '/v')
    under_test = {k: v.clone() for k, v in first.learner.agent.actor.state_dict().items()}
    fly(first)                               # the vehicle's current episode: learning goes on
    assert sent(first) == []                 # nothing newer ships while it flies
    first.learner.checkpoint(final=True)     # the stop, before it is scored
    shutil.copytree(tmp_path / 'run', tmp_path / 'copy')

    second = service_in(tmp_path / 'run')
    assert any('cut the validation after training episode 5 short' in line for line in logs)
    assert [m[:4] for m in sent(second)] == [weights[:4]]   # the very message shipped
    fly(second)
    assert sent(second) == [('validate', 2, 4, weights[3], 5, '/v')]
    second.finish_validation(2, {'episode': 5, 'episodes_per_scenario': 2,
                                 'variable': score(0, 2), 'extreme': score(1, 1)})
    newer = sent(second)
    assert len(newer) == 1 and newer[0][0] == 'weights' and newer[0][3] > weights[3]
    with (tmp_path / 'run' / 'validation.csv').open() as f:
        assert [r['episode'] for r in csv.DictReader(f)] == ['5']
    best = read_checkpoint(tmp_path / 'run' / 'best.pt')
    for name, value in under_test.items():
        assert torch.equal(best['weights']['actor'][name], value)

    # given up: by a trainer restarted without validation, or by a vehicle that cannot fly it
    assert service_in(tmp_path / 'copy', validate_every=0).learner.cut_short is None
    third = service_in(tmp_path / 'copy')
    assert [m[3] for m in sent(third)] == [weights[3]]
    fly(third, vehicle=None)
    assert [m[0] for m in sent(third)] == ['weights'] and not third.learner.holds_weights
    assert 'that a stop cut short is given up' in logs[-1]
    assert third.learner.validations_skipped == 1


def test_a_vehicles_last_episode_is_answered_with_a_validation_due_there_or_a_release(tmp_path):
    """A vehicle that awaits the trainer's word after its last episode always gets one."""
    rng, logs = np.random.default_rng(2), []
    service = learner_service(tmp_path, logs)
    for episode in range(1, 6):   # the fifth, its last, falls due: the validation is the word
        fly_training_episode(service, rng, last=episode == 5)
    assert [m[0] for m in sent_to_node(service, logs, ('validate', 'released'))] == ['validate']
    service.finish_validation(1, None)
    fly_training_episode(service, rng, last=True)    # the sixth: none due there
    assert sent_to_node(service, logs, ('validate', 'released')) == [('released', '/v')]
    fly_training_episode(service, rng, vehicle=None, last=True)   # it cannot validate: none
    fly_training_episode(service, rng)               # not its last: no word
    assert sent_to_node(service, logs, ('validate', 'released')) == []


def test_a_validation_due_when_one_cut_short_is_asked_again_is_skipped_and_counted():
    from policies.buffer import Transition
    learner = Learner(point_mass_agent(), 1.0, validate_every=1, validation_episodes=4)
    rng = np.random.default_rng(1)
    learner.store(Transition(rng.normal(size=5), rng.uniform(LOW, HIGH), 0.0,
                             rng.normal(size=5), False, False) for _ in range(20))
    learner.run_owed_updates(20)
    learner.end_episode(False, False)
    assert learner.validation_due(can_validate=True)
    learner.begin_validation(KEY)
    learner.cut_short, learner.under_test = learner.under_test, None   # as a restart leaves it
    learner.end_episode(False, False)          # episode 2: due too, but the one of 1 goes first
    assert learner.validation_due(can_validate=True) and learner.validations_skipped == 1
    assert learner.begin_validation(KEY)[:3] == (2, 4, 1)
