# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The vehicle interface and the nodes' ROS-free logic (bridge, policy, intake, learner)."""

import numpy as np
from policies import make_agent
from policies.config import UA2MDCConfig
import pytest
from sim_bridge.bridge import make_vehicle, TrainerPacing, VehicleBridge
from ua2mdc_ros.runtime.learner import Learner
from ua2mdc_ros.runtime.learner import learning_health
from ua2mdc_ros.runtime.policy_loading import DecisionSettings
from ua2mdc_ros.runtime.policy_runtime import PolicyRuntime
from ua2mdc_ros.runtime.policy_timing import LatencyWindow, WatchdogClock
from ua2mdc_ros.runtime.vehicle_intake import LearnerShape, VehicleIntake, VehicleRefused
from ua2mdc_ros.wire.interface import (decode_segments, decode_transition, decode_vector,
                                       encode_segments, encode_transition, encode_uncertainty,
                                       InterfaceError, parse_episode_event, SEQUENCE_MODULUS,
                                       vehicle_of)

SMALL = UA2MDCConfig(hidden_sizes=(16,), num_quantiles=4, buffer_size=500, batch_size=8,
                     learning_starts=8)


def test_transition_round_trip_and_errors():
    obs, nxt = np.arange(3, dtype=np.float32), np.arange(3, 6, dtype=np.float32)
    layout, data = encode_transition(obs, [0.5, -0.5], 1.25, nxt, True, False)
    assert layout == [('obs', 3), ('action', 2), ('reward', 1), ('next_obs', 3),
                      ('terminated', 1), ('truncated', 1)]
    o, a, r, n, term, trunc, seq = decode_transition(layout, data)
    assert o.tolist() == [0, 1, 2] and a.tolist() == [0.5, -0.5] and r == 1.25
    assert n.tolist() == [3, 4, 5] and term and not trunc and seq is None
    # seq travels modulo 2**24, where float32 is still exact
    numbered = encode_transition(obs, [0.5, -0.5], 1.25, nxt, True, False, seq=2**24 + 7)
    assert numbered[0][-1] == ('seq', 1) and decode_transition(*numbered).seq == 7
    assert decode_transition(*encode_transition(obs, [0, 0], 0, nxt, 0, 0, seq=2**24 - 1)
                             ).seq == 16_777_215
    for bad_seq in (-1.0, 0.5, float(SEQUENCE_MODULUS)):
        with pytest.raises(InterfaceError, match='seq'):
            decode_transition(layout + [('seq', 1)], np.append(data, np.float32(bad_seq)))
    with pytest.raises(InterfaceError):
        decode_transition(layout, data[:-1])                      # sizes do not add up
    with pytest.raises(InterfaceError):
        decode_transition(layout[:-1] + [('done', 1)], data)      # a label is missing
    bad = data.copy()
    bad[0] = np.nan
    with pytest.raises(InterfaceError):
        decode_transition(layout, bad)


def test_uncertainty_names_its_vehicle_in_an_empty_segment():
    from policies.decisions import DecisionDiagnostics
    terms = DecisionDiagnostics(*range(8))
    layout, data = encode_uncertainty(terms, 3, True, vehicle='/lander_b')
    # the README's layout: 8 decision terms, member_spread, member, weights_version, explore
    assert layout[-1] == ('vehicle:/lander_b', 0) and data.size == 12
    assert vehicle_of(layout) == '/lander_b'
    assert decode_segments(layout, data, ['cvar_mean'])['weights_version'][0] == 3
    assert vehicle_of(encode_uncertainty(terms, 3, True)[0]) is None


def test_vector_accepts_plain_publishers_and_checks_size():
    assert decode_vector([], [1.0, 2.0], 'observation').tolist() == [1.0, 2.0]
    layout, data = encode_segments([('observation', [1.0, 2.0])])
    with pytest.raises(InterfaceError):
        decode_vector(layout, data, 'observation', expected_size=3)
    with pytest.raises(InterfaceError):
        decode_segments([('a', 1), ('a', 1)], [1.0, 2.0], ['a'])


def test_weights_key_is_created_owner_only_and_checked(tmp_path, monkeypatch):
    import os

    from ua2mdc_ros.wire.weights_auth import load_or_create_key
    monkeypatch.setenv('ROS_HOME', str(tmp_path / 'ros_home'))
    key, where, created = load_or_create_key()      # the default key: created on first use
    assert created and where == tmp_path / 'ros_home' / 'ua2mdc' / 'weights.key'
    assert len(key) == 32 and os.stat(where).st_mode & 0o777 == 0o600
    assert load_or_create_key() == (key, where, False)
    assert load_or_create_key(where) == (key, where, False)   # named explicitly
    os.chmod(where, 0o644)
    with pytest.raises(ValueError, match='chmod 600'):
        load_or_create_key(where)


def test_a_named_key_file_must_exist_and_lie_in_an_owner_only_folder(tmp_path):
    import os

    from ua2mdc_ros.wire.weights_auth import load_or_create_key, main
    missing = tmp_path / 'typo.key'
    with pytest.raises(ValueError, match='does not exist'):
        load_or_create_key(missing)                  # never a new key behind a typo
    assert not missing.exists()
    shared = tmp_path / 'shared'
    shared.mkdir()
    assert main([str(shared / 'weights.key')]) == 0
    assert main([str(shared / 'weights.key')]) == 1  # never overwritten
    os.chmod(shared, 0o777)                          # anyone may swap the file for theirs
    with pytest.raises(ValueError, match='others can write'):
        load_or_create_key(shared / 'weights.key')
    os.chmod(shared, 0o700)
    assert len(load_or_create_key(shared / 'weights.key')[0]) == 32
    folder = shared / 'a_folder'                     # issue 44.11: said 'readable by others'
    folder.mkdir(mode=0o700)
    with pytest.raises(ValueError, match='not a file'):
        load_or_create_key(folder)


def test_episode_events():
    assert parse_episode_event('{"event": "end", "outcome": "landed"}')['outcome'] == 'landed'
    for text in ('not json', '{"event": "middle"}', '[1]', '[' * 3000,
                 '{"event": "end", "pad": "' + 'x' * 5000 + '"}'):
        with pytest.raises(InterfaceError):
            parse_episode_event(text)


def test_bridge_runs_episodes_counts_fallbacks_and_rejects_bad_commands():
    bridge = VehicleBridge(make_vehicle('lander'), seed=1, episode_limit=2,
                           fallback_command=[0.0, 0.0])
    start = bridge.start_episode()
    assert start['event'] == 'start' and start['episode'] == 1
    assert start['observation_size'] == 8 and start['action_low'] == [-1.0, -1.0]
    for bad in ([0.0], [np.nan, 0.0], [2.0, 0.0]):
        with pytest.raises(ValueError):
            bridge.check_command(bad)
    ends, finished, steps = [], False, 0
    while not finished:
        output = bridge.step(None if steps % 2 else bridge.check_command([-1.0, 0.0]))
        assert output.seq == steps                      # transitions numbered 0, 1, 2, ...
        steps += 1
        ends += [e for e in output.events if e['event'] == 'end']
        finished = output.finished
    assert len(ends) == 2 and bridge.fallbacks == steps // 2
    assert sum(e['steps'] for e in ends) == steps


def test_policy_runtime_settings_and_hot_swap():
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    runtime = PolicyRuntime(agent, 0, DecisionSettings(alpha=0.25, num_candidates=3), 1e9)
    command, diagnostics = runtime.decide(np.zeros(8))
    assert command.shape == (2,) and diagnostics.alpha == 0.25
    runtime.settings.alpha = 0.75
    assert runtime.decide(np.zeros(8))[1].alpha == 0.75
    with pytest.raises(ValueError):
        runtime.decide(np.zeros(3))
    assert runtime.bad_inputs == 1
    with pytest.raises(ValueError):
        DecisionSettings(alpha=0.0).validate()


def test_policy_adopts_only_signed_newer_weights_that_fit():
    key = b'\x01' * 32
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    runtime = PolicyRuntime(agent, 0, DecisionSettings(), 1e9, key=key, follow_trainer=True)
    trained = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL, seed=5)
    trainer = Learner(trained)
    trained.num_updates = 6
    message = trainer.export_weights(key)
    assert runtime.adopt(*message) == 6          # the counter: the updates behind them
    obs = np.ones((1, 8), dtype=np.float32)
    import torch
    with torch.no_grad():
        assert torch.equal(runtime.agent.actor.mean_action(torch.from_numpy(obs)),
                           trained.actor.mean_action(torch.from_numpy(obs)))
    assert runtime.agent is not trained          # built anew, never shared with the sender
    with pytest.raises(ValueError, match='not newer'):
        runtime.adopt(*message)                  # a replay
    layout, payload = trainer.export_weights(b'\x02' * 32)
    with pytest.raises(ValueError, match='signature'):
        runtime.adopt(layout, payload)           # another key
    trained.num_updates = 7                      # newer: only the body is wrong
    forged = bytearray(trainer.export_weights(key)[1])
    forged[-10] ^= 0xFF
    with pytest.raises(ValueError, match='signed digest'):
        runtime.adopt(layout, bytes(forged))     # tampered in transit
    with pytest.raises(ValueError, match='signed'):
        runtime.adopt([('sha256', 32), ('checkpoint', 10)], b'x' * 42)  # the old, unsigned
    other = make_agent('ua2mdc', 6, [-1, -1], [1, 1], SMALL)
    other.num_updates = 50
    other_trainer = Learner(other)
    other_trainer.run = trainer.run        # the run it follows, weights for another vehicle
    with pytest.raises(ValueError, match='observations'):
        runtime.adopt(*other_trainer.export_weights(key))
    assert runtime.weights_refused == 5 and runtime.weights_version == 6
    assert runtime.refusals == {'not_following': 0, 'malformed': 0, 'signature': 3,
                                'untrained': 0, 'other_run': 0, 'older': 0, 'replay': 1,
                                'unfit': 1}


def test_a_training_start_is_no_error_but_refused_weights_are():
    """Issue 44.9: the trainer's first, untrained shipment is expected, not an ERROR."""
    key = b'\x01' * 32
    runtime = PolicyRuntime(trained_agent(0), 0, DecisionSettings(mode='explore'), 1e9,
                            key=key, follow_trainer=True, untrained=True)
    runtime.decide(np.zeros(8), now=1.0)
    with pytest.raises(ValueError, match='untrained'):
        runtime.adopt(*Learner(trained_agent(0)).export_weights(key))
    level, message = runtime.health(1.5, 5.0)
    assert level == 'OK' and 'waiting for its first trained weights' in message
    runtime.first_untrained_refusal -= 31.0          # still untrained after the warm-up: WARN
    assert runtime.health(1.5, 5.0)[0] == 'WARN'
    with pytest.raises(ValueError, match='signature'):
        runtime.adopt(*Learner(trained_agent(10)).export_weights(b'\x02' * 32))
    assert runtime.health(1.5, 5.0)[0] == 'ERROR'    # an operator must act: wrong key


def trained_agent(updates, seed=5):
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL, seed=seed)
    agent.num_updates = updates
    return agent


def test_a_deployed_policy_takes_no_weights_at_all():
    key = b'\x01' * 32
    flying = PolicyRuntime(trained_agent(0), 0, DecisionSettings(), 1e9, key=key)
    with pytest.raises(ValueError, match='follow_trainer false'):
        flying.adopt(*Learner(trained_agent(10_000)).export_weights(key))
    assert flying.refusals['not_following'] == 1


def test_a_following_policy_never_takes_untrained_older_or_another_runs_weights():
    key = b'\x01' * 32
    # a policy that flies a checkpoint of 5000 updates and follows a trainer
    runtime = PolicyRuntime(trained_agent(0), 0, DecisionSettings(), 1e9, key=key,
                            follow_trainer=True, updates=5000)
    untrained = Learner(trained_agent(0))           # a fresh trainer next door
    with pytest.raises(ValueError, match='untrained'):
        runtime.adopt(*untrained.export_weights(key))
    early = Learner(trained_agent(1200))           # an old message, replayed
    with pytest.raises(ValueError, match='not newer than'):
        runtime.adopt(*early.export_weights(key))
    trainer = Learner(trained_agent(6000))
    assert runtime.adopt(*trainer.export_weights(key)) == 6000
    assert runtime.trainer_run == trainer.run             # pinned to the run it follows
    rival = Learner(trained_agent(90_000))
    rival.run = trainer.run + 1                           # a later, better-trained run
    with pytest.raises(ValueError, match='follows run'):
        runtime.adopt(*rival.export_weights(key))
    trainer.agent.num_updates = 6500
    assert runtime.adopt(*trainer.export_weights(key)) == 6500
    assert runtime.refusals == {'not_following': 0, 'malformed': 0, 'signature': 0,
                                'untrained': 1, 'other_run': 1, 'older': 1, 'replay': 0,
                                'unfit': 0}


def test_a_restarted_policy_refuses_a_replay_of_weights_older_than_its_checkpoint(tmp_path):
    """Issue 30.1: a captured message replayed to a restarted policy never rolls it back."""
    from policies.files.checkpoint import save_checkpoint
    from ua2mdc_ros.runtime.policy_loading import load_policy
    key = b'\x01' * 32
    captured = Learner(trained_agent(0)).export_weights(key)   # version 1, 0 updates
    trained_early = Learner(trained_agent(300))
    captured_trained = trained_early.export_weights(key)
    save_checkpoint(tmp_path / 'shipped.pt', trained_agent(400_000))
    loaded = load_policy(str(tmp_path / 'shipped.pt'), 'ua2mdc', 8, [-1, -1], [1, 1], 0)
    assert loaded.updates == 400_000
    for follow in (False, True):      # a restarted policy, deployed or following a trainer
        runtime = PolicyRuntime(loaded.agent, loaded.version, DecisionSettings(), 1e9, key=key,
                                follow_trainer=follow, updates=loaded.updates)
        for message in (captured, captured_trained):
            with pytest.raises(ValueError):
                runtime.adopt(*message)
        assert runtime.agent is loaded.agent and runtime.weights_refused == 2


def test_a_resumed_trainer_stays_the_run_its_policies_follow(tmp_path):
    key = b'\x01' * 32
    trainer = Learner(trained_agent(100), checkpoint_dir=tmp_path)
    policy = PolicyRuntime(trained_agent(0), 0, DecisionSettings(), 1e9, key=key,
                           follow_trainer=True)
    policy.adopt(*trainer.export_weights(key))
    trainer.save()
    resumed = Learner.resume(tmp_path, 1.0)
    assert resumed.run == trainer.run
    resumed.agent.num_updates = 200
    assert policy.adopt(*resumed.export_weights(key)) == 200


def test_a_policy_restarted_from_a_trainers_checkpoint_follows_its_run_only(tmp_path):
    """
    Issue 44.3: a restarted policy took a recorded message of another run, or of its own count.

    The trainer's latest.pt names its run; a policy started from it follows that run, refuses
    a replay of exactly its count, and takes the run's next weights.
    """
    from ua2mdc_ros.runtime.policy_loading import load_policy
    key = b'\x01' * 32
    run_b = Learner(trained_agent(500), checkpoint_dir=tmp_path)
    run_b.save()
    same_count = run_b.export_weights(key)                 # recorded: 500 updates, run B
    loaded = load_policy(str(tmp_path / 'latest.pt'), 'ua2mdc', 8, [-1, -1], [1, 1], 0)
    assert loaded.trainer_run == run_b.run and loaded.updates == 500
    policy = PolicyRuntime(loaded.agent, loaded.version, DecisionSettings(), 1e9, key=key,
                           follow_trainer=True, trainer_run=loaded.trainer_run,
                           updates=loaded.updates)
    run_a = Learner(trained_agent(90_000))
    run_a.run = run_b.run - 1                                # an earlier run, more updates
    with pytest.raises(ValueError, match='follows run'):
        policy.adopt(*run_a.export_weights(key))
    with pytest.raises(ValueError, match='not newer'):
        policy.adopt(*same_count)
    run_b.agent.num_updates = 600
    assert policy.adopt(*run_b.export_weights(key)) == 600
    # unpinned (no run recorded), the same count is refused too
    unpinned = PolicyRuntime(trained_agent(0), 0, DecisionSettings(), 1e9, key=key,
                             follow_trainer=True, updates=500)
    with pytest.raises(ValueError, match='not newer'):
        unpinned.adopt(*same_count)


def test_the_signed_header_is_checked_before_the_body_is_read():
    from ua2mdc_ros.wire.weights_auth import (sign_weights, verify_body, verify_header,
                                              WeightsVersion)
    layout, payload = sign_weights(b'k' * 32, WeightsVersion(7, 3), 42, b'checkpoint bytes')
    header = verify_header(b'k' * 32, layout, payload[:-5] + b'XXXXX')   # body not read
    assert header.version == (7, 3) and header.updates == 42
    with pytest.raises(InterfaceError, match='signed digest'):
        verify_body(header, layout, payload[:-5] + b'XXXXX')
    assert verify_body(header, layout, payload) == b'checkpoint bytes'


def test_a_held_or_finished_vehicle_is_not_lost_but_a_silent_one_is():
    runtime = PolicyRuntime(trained_agent(0), 0, DecisionSettings(), 1e9)
    assert runtime.input_state(0.0, 1.0) == 'waiting'
    runtime.decide(np.zeros(8), now=10.0)
    assert runtime.input_state(10.5, 1.0) == 'flying'
    runtime.note_vehicle_event({'event': 'hold'}, now=10.6)   # paced: the bridge waits
    runtime.note_vehicle_event({'event': 'hold'}, now=11.4)
    assert runtime.input_state(12.0, 1.0) == 'held'
    assert runtime.health(12.0, 1.0)[0] == 'OK'
    assert runtime.input_state(12.5, 1.0) == 'lost'   # the announcements stopped: lost
    assert runtime.health(12.5, 1.0)[0] == 'ERROR'
    runtime.decide(np.zeros(8), now=20.0)
    runtime.note_vehicle_event({'event': 'stop'}, now=20.1)   # it finished its episodes
    assert runtime.input_state(30.0, 1.0) == 'stopped'
    runtime.note_vehicle_event({'event': 'start'}, now=31.0)
    assert runtime.input_state(31.5, 1.0) == 'lost'


def test_the_watchdog_defers_its_verdict_after_a_stall_of_its_own():
    clock = WatchdogClock(0.25)
    assert [clock.on_time(t) for t in (0.0, 0.25, 0.51, 0.99)] == [True] * 4   # within 2 periods
    assert clock.on_time(1.6) is False      # 0.61 s since the last tick: this process stalled
    assert clock.on_time(1.85) is True      # the next tick judges, once the queue was read
    assert clock.late_ticks == 1


def test_no_command_is_ever_non_finite_or_out_of_bounds():
    agent = make_agent('ua2mdc', 8, [0.0, -2.0], [1.0, 2.0], SMALL)
    runtime = PolicyRuntime(agent, 0, DecisionSettings(), 1e9, fallback_command=[0.0, 0.0],
                            max_observation_abs=100.0)
    with pytest.raises(ValueError, match='max_observation_abs'):
        runtime.decide(np.full(8, 1e38, np.float32))
    import torch
    with torch.no_grad():
        agent.actor.layers[-1].bias_mu.fill_(float('nan'))
    command, _ = runtime.decide(np.zeros(8), now=5.0)
    assert command.tolist() == [0.0, 0.0] and runtime.bad_commands == 1
    assert runtime.health(5.5, 1.0)[0] == 'ERROR'
    with pytest.raises(ValueError, match='fallback_command'):
        PolicyRuntime(agent, 0, DecisionSettings(), 1e9, fallback_command=[0.0])
    with pytest.raises(ValueError, match='fallback_command'):
        PolicyRuntime(agent, 0, DecisionSettings(), 1e9, fallback_command=[-1.0, 0.0])


def test_in_node_latency_window_keeps_the_last_samples_and_reports_percentiles():
    window = LatencyWindow(size=3)
    assert window.summary() == {}
    for seconds in (0.100, 0.001, 0.002, 0.003):  # the first falls out of the window
        window.record(seconds)
    summary = window.summary()
    assert summary['in_node_samples'] == 3
    assert summary['in_node_ms_p50'] == pytest.approx(2.0)          # middle of 1, 2, 3 ms
    assert summary['in_node_ms_p99'] == pytest.approx(2.0 + 0.98)   # 98 % of the way 2 -> 3


def test_policy_health_levels():
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    runtime = PolicyRuntime(agent, 0, DecisionSettings(), epistemic_warn_threshold=-1.0)
    assert runtime.health(0.0, 1.0)[0] == 'WARN'              # nothing received yet
    runtime.decide(np.zeros(8), now=10.0)
    assert runtime.health(10.5, 1.0)[0] == 'WARN'             # spread above a -1 threshold
    assert runtime.health(12.0, 1.0)[0] == 'ERROR'            # input stopped
    calm = PolicyRuntime(agent, 0, DecisionSettings(), epistemic_warn_threshold=1e9)
    with pytest.raises(ValueError):
        calm.decide(np.zeros(3), now=20.0)
    calm.decide(np.zeros(8), now=20.5)
    assert calm.health(21.0, 1.0)[0] == 'WARN'                # a recent bad input
    calm.decide(np.zeros(8), now=40.0)
    assert calm.health(40.5, 1.0) == ('OK', 'deciding')        # aged out after 10 s


def declare(runtime, vehicle='/lander', obs_size=8, low=(-1.0, -1.0), high=(1.0, 1.0)):
    """Send the episode start that declares a vehicle's sizes and bounds, as sim_bridge does."""
    runtime.record_episode(vehicle, {'event': 'start', 'episode': 1, 'observation_size': obs_size,
                                     'action_low': list(low), 'action_high': list(high)})


def send(runtime, obs, action, reward=0.0, next_obs=None, seq=None, vehicle='/lander',
         declared=True):
    """
    Return a transition as a vehicle publishes it, received by the trainer runtime.

    A vehicle not heard of yet declares the trainer's sizes first, unless declared is False.
    """
    stats = runtime.vehicles.get(vehicle)
    if declared and (stats is None or not (stats.vetted or stats.refusal)):
        declare(runtime, vehicle)
    next_obs = obs if next_obs is None else next_obs
    runtime.receive(vehicle, *encode_transition(obs, action, reward, next_obs, False, False,
                                                seq=seq))


LANDER = LearnerShape(8, 2, [-1.0, -1.0], [1.0, 1.0])


def test_the_learner_owes_updates_and_resumes(tmp_path):
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    intake = VehicleIntake(LearnerShape.of(agent))
    learner = Learner(agent, updates_per_transition=0.5, checkpoint_dir=tmp_path)
    rng = np.random.default_rng(0)
    for seq in range(40):
        send(intake, rng.normal(size=8), rng.uniform(-1, 1, 2), 1.0, rng.normal(size=8), seq)
    # the intake only queues: the learner stores what it is handed, then pays updates
    assert len(intake.queue) == 40 and len(agent.buffer) == 0
    assert learner.store(intake.take()) == 40
    # the first 7 arrive before learning starts; 33 owe 0.5 each
    assert learner.owed == pytest.approx(16.5)
    assert learner.run_owed_updates(100) == 16 and agent.num_updates == 16
    with pytest.raises(VehicleRefused, match='sends 3 observations'):
        send(intake, np.zeros(3), [0, 0], vehicle='/small', declared=False)
    with pytest.raises(ValueError, match='max_observation_abs'):
        send(intake, np.full(8, 1e38), [0, 0])
    with pytest.raises(ValueError, match='max_reward_abs'):
        send(intake, np.zeros(8), [0, 0], 1e30)
    with pytest.raises(ValueError):
        intake.receive('/lander', [('obs', 8)], np.zeros(8))    # not a transition at all
    with pytest.raises(ValueError, match="outside the trainer's bounds"):
        send(intake, np.zeros(8), [9.0, 0])       # declared ours: this transition alone
    assert intake.rejected == 5 and learner.transitions == 40 and not intake.take()
    assert intake.health() == ('WARN', '5 transitions refused so far')
    assert intake.health()[0] == 'OK'             # said once per new refusal
    lander = intake.vehicles['/lander']
    assert (lander.received, lander.stored, lander.refused, lander.lost) == (44, 40, 4, 0)
    assert not np.any(np.abs(agent.buffer.obs[:len(agent.buffer)]) > 1e4)
    intake.record_episode('/lander', {'event': 'end', 'outcome': 'crashed', 'success': False})
    intake.record_episode('/lander', {'event': 'end', 'outcome': 'landed', 'success': True})
    assert intake.stats()['crash_rate'] == 0.5 and intake.stats()['/lander/crash_rate'] == 0.5
    learner.export_weights(b'k' * 32)
    learner.save()
    resumed = Learner.resume(tmp_path, 0.5, vehicle_sizes=(8, [-1, -1], [1, 1]))
    assert resumed.agent.num_updates == 16 and len(resumed.agent.buffer) == 40
    assert resumed.weights_version == learner.weights_version
    # 40 stored, 0.5 owed -> 39 fully learned; a paced vehicle also stops waiting for the 4
    # refused ones
    intake.note_learned(learner.learned)
    assert learner.learned == 39 and lander.learned == 39 and lander.handled == 43
    assert resumed.learned == 0 and resumed.transitions == 40
    # a trainer of other sizes refuses to resume this state, in one line
    with pytest.raises(ValueError, match='cannot be resumed by this trainer'):
        Learner.resume(tmp_path, 0.5, vehicle_sizes=(5, [-1, -1], [1, 1]))


def test_the_intake_counts_lost_transitions_by_seq_and_vehicle_restarts():
    intake = VehicleIntake(LANDER)
    for seq in (0, 1, 2, 5, 6, 10):          # 3, 4, 7, 8, 9 never arrive
        send(intake, np.zeros(8), [0, 0], seq=seq)
    for seq in (0, 1):                       # the vehicle restarted: not a loss
        send(intake, np.zeros(8), [0, 0], seq=seq)
    for seq in (SEQUENCE_MODULUS - 1, 0):    # a wrap of the modulus is not a loss either
        send(intake, np.zeros(8), [0, 0], seq=seq, vehicle='/other')
    for seq in (3, 4):                       # heard from seq 3: 0-2 went out before we listened
        send(intake, np.zeros(8), [0, 0], seq=seq, vehicle='/late')
    for seq in (2, 3):                       # it restarted, and we missed its first two again
        send(intake, np.zeros(8), [0, 0], seq=seq, vehicle='/late')
    lander, other = intake.vehicles['/lander'], intake.vehicles['/other']
    assert (lander.lost, lander.restarts, other.lost, other.restarts) == (5, 1, 0, 0)
    late = intake.vehicles['/late']
    assert (lander.unheard, late.unheard, late.lost, late.restarts) == (0, 5, 0, 1)
    assert intake.stats()['lost_transitions'] == 5
    assert intake.stats()['/late/unheard'] == 5
    assert lander.health() == ('WARN', '5 transitions lost (gaps in seq) so far')
    assert len(intake.take()) == 14
    assert lander.stored == 8 and other.stored == 2
    assert late.health() == ('OK', '4 transitions stored, none lost, 5 sent before it heard '
                             'the vehicle')


def test_the_intake_counts_episode_events_it_missed():
    intake = VehicleIntake(LANDER)

    def end(episode, vehicle='/lander'):
        intake.record_episode(vehicle, {'event': 'end', 'episode': episode,
                                        'outcome': 'landed', 'success': True})
    for episode in (1, 2, 5, 6, 9):          # 3, 4, 7 and 8 never arrived
        end(episode)
    for episode in (1, 2):                   # the vehicle started again: nothing missed
        end(episode)
    for episode in (3, 4):                   # heard from 3: 1-2 ended before we listened
        end(episode, '/late')
    lander, late = intake.vehicles['/lander'], intake.vehicles['/late']
    assert (lander.episodes_missed, late.episodes_missed) == (4, 0)
    assert intake.stats()['/lander/episodes_missed'] == 4
    assert intake.stats()['/lander/episodes_recent'] == 7
    assert lander.health() == ('WARN', '4 episode events missed so far')
    assert lander.health()[0] == 'OK'        # said once per new miss, as for lost transitions


def test_the_intake_warns_on_losses_once_and_errors_on_a_mismatched_vehicle():
    runtime = VehicleIntake(LANDER, vehicles=('/lander', '/small'))
    send(runtime, np.zeros(8), [0, 0], seq=0)
    send(runtime, np.zeros(8), [0, 0], seq=3)
    lander = runtime.vehicles['/lander']
    assert lander.health() == ('WARN', '2 transitions lost (gaps in seq) so far')
    assert lander.health()[0] == 'OK'        # no new losses since the last look
    # a vehicle of other sizes: its first refusal says so once, then each is only counted
    firsts = []
    for seq in range(50):
        try:
            send(runtime, np.zeros(5), [0, 0], seq=seq, vehicle='/small', declared=False)
        except VehicleRefused as error:
            firsts.append(error.first)
    assert firsts == [True] + [False] * 49
    small = runtime.vehicles['/small']
    level, message = small.health()
    assert level == 'ERROR' and 'sends 5 observations' in message and small.refused == 50
    assert small.handled == 50               # a paced vehicle does not wait for refusals
    # a start event that declares other bounds, from a vehicle not yet vetted, is refused the
    # same way, and the refusal holds (ERROR) until the vehicle has been silent for
    # LEAVE_AFTER_S
    fresh = runtime.vehicle('/fresh')
    with pytest.raises(VehicleRefused):
        declare(runtime, '/fresh', low=(0, 0))
    with pytest.raises(VehicleRefused):
        declare(runtime, '/fresh')
    assert fresh.health()[0] == 'ERROR'
    import time
    runtime.notice_departures(time.monotonic() + 11.0)
    declare(runtime, '/fresh')
    assert fresh.health()[0] == 'OK'
    # from the vetted lander, such a start is refused alone (issue 44.4): it stays OK
    with pytest.raises(ValueError, match='the vehicle kept') as refused:
        declare(runtime, '/lander', low=(0, 0))
    assert not isinstance(refused.value, VehicleRefused) and lander.health()[0] == 'OK'


def test_owed_updates_beyond_the_cap_are_forgone_and_counted():
    config = UA2MDCConfig(hidden_sizes=(8,), num_quantiles=2, buffer_size=500, batch_size=4,
                          learning_starts=4)
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], config)
    intake = VehicleIntake(LearnerShape.of(agent))
    learner = Learner(agent, updates_per_transition=2.0, max_updates_owed=10)
    for seq in range(20):
        send(intake, np.zeros(8), [0, 0], seq=seq)
    learner.store(intake.take())
    # 17 transitions owe 2 updates each once learning starts: 34 owed, 10 kept, 24 forgone
    assert learner.owed == 10 and learner.updates_forgone == 24
    level, message = learning_health(learner.stats(), learner.last_metrics, 0.0)
    assert level == 'WARN' and message.startswith('24 owed updates forgone')
    assert learning_health(learner.stats(), learner.last_metrics, 24.0)[0] == 'OK'
    assert learner.run_owed_updates(100) == 10
    intake.note_learned(learner.learned)
    assert agent.num_updates == 10 and intake.vehicles['/lander'].learned == 20
    learner.last_metrics = {'loss/critic': float('nan')}
    assert learning_health(learner.stats(), learner.last_metrics, 24.0) == \
        ('ERROR', 'non-finite loss/critic in the last update')


def test_pacing_holds_and_releases_with_the_trainers_count():
    pacing = TrainerPacing(max_unlearned=2)
    for _ in range(3):
        pacing.on_sent()
    assert not pacing.behind()      # no trainer has reported: nothing to wait for
    pacing.on_learned(0)
    assert not pacing.behind()      # those 3 went out before the trainer listened
    for _ in range(3):
        pacing.on_sent()
    assert pacing.behind()          # 3 sent since, none learned
    pacing.on_learned(1)
    assert not pacing.behind()      # 2 outstanding
    assert not TrainerPacing(0).behind()


def test_pacing_survives_either_side_restarting():
    # a trainer that has run before this vehicle started reports a large count at once
    pacing = TrainerPacing(max_unlearned=2)
    pacing.on_learned(86_995)
    assert pacing.unlearned == 0
    for _ in range(3):
        pacing.on_sent()
    assert pacing.behind()
    pacing.on_learned(86_997)
    assert pacing.unlearned == 1 and not pacing.behind()
    # the trainer restarts: its count starts again from 0
    pacing.on_learned(0)
    assert pacing.unlearned == 0
    for _ in range(3):
        pacing.on_sent()
    pacing.on_learned(2)
    assert pacing.unlearned == 1
    # a silent trainer: the vehicle stops waiting for what it sent so far
    for _ in range(5):
        pacing.on_sent()
    assert pacing.behind()
    pacing.give_up_waiting()
    assert pacing.unlearned == 0
    for _ in range(50):                  # while it is gone: full rate, no more holds
        pacing.on_sent()
        assert not pacing.behind()
    pacing.on_learned(7)                 # it is back (restarted): paced again, from now
    assert pacing.unlearned == 0
    for _ in range(3):
        pacing.on_sent()
    assert pacing.behind()


def test_corrupted_tensor_bytes_and_non_finite_weights_never_load_or_save(tmp_path):
    from policies.files.checkpoint import (checkpoint_dict, from_bytes, read_checkpoint,
                                           save_checkpoint, to_bytes)
    import torch
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    save_checkpoint(tmp_path / 'good.pt', agent)
    assert read_checkpoint(tmp_path / 'good.pt')['digest']
    saved = checkpoint_dict(agent)
    saved['weights']['critic']['layers.0.weight'][0, 0, 0] += 1.0   # the zip stays intact
    with pytest.raises(ValueError, match='digest'):
        from_bytes(to_bytes(saved))
    with torch.no_grad():
        agent.critic.layers[0].weight[0, 0, 0] = float('inf')
    with pytest.raises(ValueError, match='non-finite'):
        save_checkpoint(tmp_path / 'good.pt', agent)
    assert from_bytes((tmp_path / 'good.pt').read_bytes())   # the last good file stays


def test_an_unusable_resume_state_falls_back_to_the_previous_one(tmp_path):
    from policies.files.checkpoint import load_resume_state, previous_path, save_resume_state
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    path = tmp_path / 'resume.pt'
    save_resume_state(path, agent, {'run': {'episodes': 1}})
    agent.num_updates = 5
    save_resume_state(path, agent, {'run': {'episodes': 2}})
    assert previous_path(path).exists()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF                                    # a flipped byte
    path.write_bytes(bytes(data))
    warnings = []
    resumed, state = load_resume_state(path, warn=warnings.append)
    assert state['run']['episodes'] == 1 and resumed.num_updates == 0
    assert len(warnings) == 1 and str(path) in warnings[0] and 'resume.prev.pt' in warnings[0]
    with pytest.raises(ValueError, match=str(path)):
        load_resume_state(path, fallback=False)


def test_a_fresh_trainer_never_overwrites_a_trained_run(tmp_path):
    from policies.files.checkpoint import save_checkpoint
    Learner.check_fresh_start(tmp_path, overwrite=False)      # empty: fine
    save_checkpoint(tmp_path / 'latest.pt', make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL))
    with pytest.raises(ValueError, match='overwrite_checkpoints'):
        Learner.check_fresh_start(tmp_path, overwrite=False)
    Learner.check_fresh_start(tmp_path, overwrite=True)
    assert Learner.resume(tmp_path, 1.0) is None               # no resume state


def test_td3_explores_randomly_through_a_policy_only_while_its_weights_are_untrained():
    from policies.config import ddpg_config
    small = ddpg_config(hidden_sizes=(16,), buffer_size=1)
    agent = make_agent('ddpg', 8, [-1, -1], [1, 1], small)
    key = b'k' * 32
    runtime = PolicyRuntime(agent, 0, DecisionSettings(mode='explore'), 1e9, key=key,
                            untrained=True, follow_trainer=True)
    import torch
    random_actions = np.array([runtime.decide(np.zeros(8))[0] for _ in range(200)])
    # uniform on [-1, 1]: spread far beyond the 0.1 exploration noise around mu(s)
    assert random_actions.std(axis=0).min() > 0.4
    trained = make_agent('ddpg', 8, [-1, -1], [1, 1], small, seed=3)
    trained.num_updates = 250
    runtime.adopt(*Learner(trained).export_weights(key))
    with torch.no_grad():
        mean = runtime.agent.actor(torch.zeros(1, 8))[0].numpy()
    noisy_actions = np.array([runtime.decide(np.zeros(8))[0] for _ in range(200)])
    assert np.abs(noisy_actions.mean(axis=0) - mean).max() < 0.05   # mu(s) plus N(0, 0.1)
    assert noisy_actions.std(axis=0).max() < 0.15


def hand_made_alarm(threshold=0.5):
    from policies.safety.alarm import AlarmCalibration
    return AlarmCalibration(weights=(2.0, 1.0, 0.0, 0.0, 0.0), bias=0.0,
                            feature_mean=(0.0,) * 5, feature_scale=(1.0,) * 5,
                            window=5, horizon_s=2.0, step_hz=50.0, threshold=threshold,
                            false_alarm_rate=0.01, fitted_on='a test')


def test_a_calibrated_policy_publishes_crash_risk_and_alarm_and_warns_while_it_is_up():
    import math
    agent = trained_agent(10)
    runtime = PolicyRuntime(agent, 0, DecisionSettings(), 1e9, alarm=hand_made_alarm(0.0))
    obs = np.zeros(8, dtype=np.float32)
    _, diagnostics = runtime.decide(obs, now=1.0)
    risk, on = runtime.last_alarm
    # weights 2 and 1 on log spread and log max spread (one decision: the same), nothing else
    assert risk == pytest.approx(1 / (1 + diagnostics.epistemic_std ** -3.0), rel=1e-9)
    assert math.isfinite(risk)
    assert 0.0 <= risk <= 1.0 and on   # threshold 0: always up
    layout, data = encode_uncertainty(diagnostics, 0, False, '/lander', runtime.last_alarm)
    segments = decode_segments(layout, data, ('crash_risk', 'alarm'))
    assert segments['crash_risk'][0] == pytest.approx(risk) and segments['alarm'][0] == 1.0
    level, message = runtime.health(1.0, 5.0)
    assert level == 'WARN' and 'crash alarm' in message
    assert runtime.alarms_raised == 1 and runtime.alarm_decisions == 1
    runtime.decide(obs, now=1.02)
    assert runtime.alarms_raised == 1 and runtime.alarm_decisions == 2   # still the same one
    never = PolicyRuntime(agent, 0, DecisionSettings(), 1e9, alarm=hand_made_alarm(1.0))
    never.decide(obs, now=1.0)
    assert not never.last_alarm[1] and never.health(1.0, 5.0)[0] == 'OK'


def test_a_policy_without_calibration_publishes_no_alarm_and_new_weights_drop_it():
    key = b'\x01' * 32
    plain = PolicyRuntime(trained_agent(10), 0, DecisionSettings(), 1e9)
    _, diagnostics = plain.decide(np.zeros(8, dtype=np.float32), now=1.0)
    assert plain.last_alarm is None
    layout, _ = encode_uncertainty(diagnostics, 0, False, '/lander', plain.last_alarm)
    assert not {'crash_risk', 'alarm'} & {label for label, _ in layout}
    # a calibration belongs to the weights it was fitted on: a trainer's next weights have none
    following = PolicyRuntime(trained_agent(10), 0, DecisionSettings(), 1e9, key=key,
                              follow_trainer=True, alarm=hand_made_alarm())
    following.adopt(*Learner(trained_agent(50)).export_weights(key))
    following.decide(np.zeros(8, dtype=np.float32), now=1.0)
    assert following.alarm is None and following.last_alarm is None


def test_the_alarm_calibration_round_trips_through_the_checkpoint(tmp_path):
    from policies.safety.alarm import CALIBRATION_KEY
    from policies.files.checkpoint import read_checkpoint, save_checkpoint, to_bytes
    from ua2mdc_ros.runtime.policy_loading import load_policy
    save_checkpoint(tmp_path / 'plain.pt', trained_agent(10))
    assert load_policy(str(tmp_path / 'plain.pt'), 'ua2mdc', 8, [-1, -1], [1, 1], 0).alarm is None
    saved = read_checkpoint(tmp_path / 'plain.pt')
    saved['metadata'] = {**saved.get('metadata', {}), CALIBRATION_KEY: hand_made_alarm().to_dict()}
    (tmp_path / 'calibrated.pt').write_bytes(to_bytes(saved))
    loaded = load_policy(str(tmp_path / 'calibrated.pt'), 'ua2mdc', 8, [-1, -1], [1, 1], 0)
    assert loaded.alarm == hand_made_alarm()
    saved['metadata'][CALIBRATION_KEY] = {**hand_made_alarm().to_dict(), 'window': 0}
    (tmp_path / 'broken.pt').write_bytes(to_bytes(saved))
    with pytest.raises(ValueError):
        read_checkpoint(tmp_path / 'broken.pt')


# float32 of the lander's bound, as a command crosses the wire, and a real overshoot
ON_THE_BOUND = float(np.nextafter(np.float32(1.0), np.float32(2.0)))


@pytest.mark.parametrize('action, inside', [
    ([1.0, -1.0], True), ([ON_THE_BOUND, 0.0], True), ([1.0 + 1.5e-6, 0.0], True),
    ([1.0 + 1e-4, 0.0], False), ([0.0, -1.01], False), ([float('nan'), 0.0], False)])
def test_the_bridge_the_policy_and_the_trainer_read_one_bounds_rule(action, inside):
    """An action is within the lander's bounds for all three readers, or for none of them."""
    from ua2mdc_ros.runtime.policy_loading import check_command_fits
    bridge = VehicleBridge(make_vehicle('lander'))
    intake = VehicleIntake(LANDER)
    send(intake, np.zeros(8), [0.0, 0.0])          # declared: a misfit is refused alone
    verdicts = []
    for check in (lambda: bridge.check_command(action),
                  lambda: check_command_fits(action, bridge.action_low, bridge.action_high,
                                             'command'),
                  lambda: send(intake, np.zeros(8), action)):
        try:
            check()
            verdicts.append(True)
        except ValueError:
            verdicts.append(False)
    bridge.close()
    assert verdicts == [inside] * 3
