# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""What a peer on the domain, a full disk or a kill -9 can do to the nodes' logic (ROS-free)."""

import json

import numpy as np
from policies.config import UA2MDCConfig
from policies.files.checkpoint import (load_resume_state, make_agent, previous_path,
                                       remove_stale_temp_files, save_resume_state)
import pytest
from ua2mdc_ros.ros.node_helpers import telemetry_float
from ua2mdc_ros.runtime.learner import Learner
from ua2mdc_ros.runtime.vehicle_intake import LearnerShape, VehicleIntake, VehicleRefused
from ua2mdc_ros.wire.interface import encode_transition, InterfaceError, parse_episode_event

SMALL = UA2MDCConfig(hidden_sizes=(16,), num_quantiles=4, buffer_size=500, batch_size=8,
                     learning_starts=8)


def intake(low=(-1.0, -1.0), high=(1.0, 1.0)):
    return VehicleIntake(LearnerShape(8, 2, list(low), list(high)))


def learner(**options):
    return Learner(make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0], SMALL), **options)


def transition(action, seq, end=False):
    obs = np.zeros(8)
    return encode_transition(obs, action, 0.0, obs, end, False, seq=seq)


@pytest.mark.parametrize('text', [
    '{"event": "end", "episode": 1' + '0' * 400 + '}',     # an integer too large for a float
    '{"event": "end", "episode": -3}',
    '{"event": "end", "episode": true}',
    '{"event": "start", "observation_size": Infinity}',
    '{"event": "start", "observation_size": 8.5}',
    '{"event": "start", "observation_size": 8, "action_low": [NaN, 0]}',
    '{"event": "start", "observation_size": 8, "action_low": "[-1, -1]"}',
    '{"event": "end", "return": 1e400}',
    '{"event": "end", "steps": "12"}',
    '{"event": "end", "outcome": "exploded"}',
    '{"event": "end", "success": 1}',
    '{"event": "hold", "held_s": NaN}',
])
def test_every_numeric_field_of_an_event_is_range_checked_before_use(text):
    with pytest.raises(InterfaceError, match='out of type or range'):
        parse_episode_event(text)


def test_a_statistic_too_large_for_a_float_is_sent_as_nan_not_an_exception():
    assert np.isnan(telemetry_float(10 ** 400)) and np.isnan(telemetry_float('x'))
    assert telemetry_float(3) == 3.0


def test_a_vehicle_of_other_bounds_is_refused_whole_with_nothing_stored():
    """Issue 30.5: an undeclared vehicle flying [-1, 1] to a trainer of [-0.5, 0.5]."""
    runtime = intake(low=(-0.5, -0.5), high=(0.5, 0.5))
    rng = np.random.default_rng(0)
    refusals = []
    for seq in range(200):   # mostly within [-0.5, 0.5], now and then beyond
        try:
            runtime.receive('/wide', *transition(rng.uniform(-1, 1, 2) * 0.6, seq))
        except VehicleRefused as error:
            refusals.append((error.first, str(error)))
    wide = runtime.vehicles['/wide']
    assert runtime.take() == [] and wide.stored == 0
    assert wide.received == wide.refused == 200
    assert refusals[0][0] and not any(first for first, _ in refusals[1:])
    assert '[-0.5, -0.5]..[0.5, 0.5]' in refusals[0][1]    # names the trainer's bounds
    assert wide.health()[0] == 'ERROR' and wide.health()[0] == 'ERROR'   # until it leaves


def test_a_declared_mismatch_stores_nothing_sent_before_its_declaration_arrived():
    runtime = intake()
    for seq in range(6):     # transitions can arrive before the start event that declares
        runtime.receive('/other', *transition([0.1, 0.1], seq))
    with pytest.raises(VehicleRefused):
        runtime.record_episode('/other', parse_episode_event(json.dumps(
            {'event': 'start', 'observation_size': 8, 'action_low': [0, 0],
             'action_high': [2, 2]})))
    assert runtime.take() == []
    assert runtime.vehicles['/other'].stored == 0 and runtime.vehicles['/other'].refused == 6
    with pytest.raises(VehicleRefused):   # still refused: statuses stay ERROR
        runtime.receive('/other', *transition([0.1, 0.1], 6))
    assert runtime.vehicles['/other'].health()[0] == 'ERROR'


@pytest.mark.parametrize('how_vetted', ['declared', 'clean_episode'])
def test_one_forged_start_event_does_not_stop_a_vetted_vehicle(how_vetted):
    """Issue 44.4: one start declaring 7 observations refused the lander whole."""
    runtime = intake()
    if how_vetted == 'declared':
        runtime.record_episode('/lander', parse_episode_event(json.dumps(
            {'event': 'start', 'observation_size': 8, 'action_low': [-1, -1],
             'action_high': [1, 1]})))
    else:
        for seq in range(5):
            runtime.receive('/lander', *transition([0.2, -0.2], seq, end=seq == 4))
    runtime.take()
    stored = runtime.vehicles['/lander'].stored
    with pytest.raises(ValueError, match='the event is refused, the vehicle kept') as refused:
        runtime.record_episode('/lander', parse_episode_event(json.dumps(
            {'event': 'start', 'observation_size': 7})))
    assert not isinstance(refused.value, VehicleRefused)
    for seq in range(10, 610):                     # the next 600 genuine transitions
        runtime.receive('/lander', *transition([0.1, 0.1], seq))
    runtime.take()
    lander = runtime.vehicles['/lander']
    assert lander.stored == stored + 600 and lander.refused == 0
    assert lander.health()[0] != 'ERROR'


def test_an_undeclared_vehicle_is_taken_in_after_a_clean_episode():
    runtime = intake()
    for seq in range(4):
        runtime.receive('/quiet', *transition([0.2, -0.2], seq))
    assert runtime.take() == []                  # held back until its episode ends
    runtime.receive('/quiet', *transition([0.2, -0.2], 4, end=True))
    assert len(runtime.take()) == 5 and runtime.vehicles['/quiet'].stored == 5


def rewarded(action, seq, reward, end=False):
    """Return a transition whose reward tells which vehicle sent it."""
    obs = np.zeros(8)
    return encode_transition(obs, action, reward, obs, end, False, seq=seq)


def test_a_vehicle_refused_after_it_was_vetted_leaves_nothing_to_learn_from():
    """
    Issue 44.6: a vehicle vetted by a gentle first episode, then refused, kept what it stored.

    Two vehicles interleave; /shifty (reward 7) flies a clean episode, is vetted and stored,
    then sends an action beyond the trainer's bounds. Its transitions are taken back from the
    replay memory: no batch sampled afterwards holds one, and /steady's (reward 1) all stay.
    """
    runtime, learning = intake(), learner()
    for seq in range(60):
        runtime.receive('/steady', *rewarded([0.1, 0.1], seq, 1.0, end=seq % 20 == 19))
        runtime.receive('/shifty', *rewarded([0.2, -0.2], seq, 7.0, end=seq % 20 == 19))
        learning.store(runtime.take())
    buffer = learning.agent.buffer
    assert len(buffer) == 120 and set(buffer.reward[:120]) == {1.0, 7.0}
    with pytest.raises(VehicleRefused, match='60 transitions it had stored are taken back'):
        runtime.receive('/shifty', *rewarded([3.0, 0.0], 60, 7.0))
    learning.store(runtime.take())
    assert learning.forget(runtime.take_forgotten()) == 60
    assert runtime.take_forgotten() == []      # taken once
    assert len(buffer) == 60 and runtime.vehicles['/shifty'].forgotten == 60
    sampled = np.concatenate([buffer.sample(64).reward.numpy() for _ in range(50)])
    assert set(sampled) == {1.0}
    for seq in range(60, 600):     # what overwrites a forgotten slot is sampled as usual
        runtime.receive('/steady', *rewarded([0.1, 0.1], seq, 2.0))
        learning.store(runtime.take())
    assert len(buffer) == buffer.capacity and not buffer.forgotten.any()


def test_forgotten_transitions_stay_forgotten_over_a_resume():
    """The replay memory's state carries what was taken back; older states have none."""
    source = learner()
    for seq in range(30):
        source.store([runtime_transition(seq)])
    source.forget(range(10, 20))
    state = source.agent.buffer.state_dict()
    restored = learner()
    restored.agent.buffer.load_state_dict(state)
    assert len(restored.agent.buffer) == 20
    assert restored.agent.buffer.forgotten[10:20].all()
    del state['forgotten']          # a state saved before forgetting existed
    restored.agent.buffer.load_state_dict(state)
    assert len(restored.agent.buffer) == 30


def runtime_transition(seq):
    from policies.transition import Transition
    obs = np.full(8, float(seq))
    return Transition(obs, [0.0, 0.0], float(seq), obs, False, False)


def test_an_undeclared_vehicle_stored_is_a_warning_to_declare_its_bounds():
    """Issue 44.6: a trainer with wider bounds than the vehicle's cannot tell: it says so."""
    runtime = intake()
    for seq in range(5):
        runtime.receive('/quiet', *transition([0.2, -0.2], seq, end=seq == 4))
    runtime.take()
    level, message = runtime.vehicles['/quiet'].health()
    assert level == 'WARN' and 'declare observation_size, action_low and action_high' in message
    runtime.record_episode('/declared', parse_episode_event(json.dumps(
        {'event': 'start', 'observation_size': 8, 'action_low': [-1, -1],
         'action_high': [1, 1]})))
    runtime.receive('/declared', *transition([0.2, -0.2], 0))
    runtime.take()
    assert runtime.vehicles['/declared'].health()[0] == 'OK'


def test_a_corrupt_resume_state_is_never_rotated_over_its_good_fallback(tmp_path):
    """Issue 30.8: after a fall back to resume.prev.pt, the next save keeps that good file."""
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1], SMALL)
    path = tmp_path / 'resume.pt'
    agent.num_updates = 1
    save_resume_state(path, agent)
    agent.num_updates = 2
    save_resume_state(path, agent)                     # prev: 1, current: 2
    path.write_bytes(path.read_bytes()[:1000])         # current corrupted
    warnings = []
    resumed, _ = load_resume_state(path, warn=warnings.append)
    assert resumed.num_updates == 1 and 'falling back' in warnings[0]
    resumed.num_updates = 3
    save_resume_state(path, resumed)                   # must not rotate the corrupt file
    assert load_resume_state(previous_path(path), fallback=False)[0].num_updates == 1
    assert load_resume_state(path, fallback=False)[0].num_updates == 3
    resumed.num_updates = 4
    save_resume_state(path, resumed)                   # a good one rotates as before
    assert load_resume_state(previous_path(path), fallback=False)[0].num_updates == 3


def test_a_full_disk_is_a_counted_checkpoint_failure_not_an_update_failure(tmp_path):
    """Issue 30.7: an I/O error while checkpointing is named, counted, and learning goes on."""
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder')
    runtime = learner(checkpoint_dir=blocker / 'checkpoints')   # every write fails (OSError)
    failure = runtime.checkpoint()
    assert failure is not None and 'Error' in failure and runtime.checkpoint_failures == 1
    runtime.agent.num_updates = 5
    assert runtime.checkpoint(final=True) is not None and runtime.checkpoint_failures == 2


def test_after_a_kill_the_trainer_says_what_was_lost_and_removes_temp_files(tmp_path):
    """Issue 30.9: kill -9 leaves temp files and loses updates; the next start names both."""
    runtime = learner(checkpoint_dir=tmp_path)
    runtime.agent.num_updates, runtime.transitions = 100, 150
    assert runtime.checkpoint() is None
    runtime.agent.num_updates, runtime.transitions = 320, 380
    runtime.write_progress()                            # the last second before kill -9
    (tmp_path / '.resume.pt.abc123.tmp').write_bytes(b'half a save')
    assert remove_stale_temp_files(tmp_path) == 1 and not list(tmp_path.glob('.*.tmp'))
    resumed = Learner.resume(tmp_path, 1.0)
    assert resumed.lost_since_checkpoint(resumed=True) == {'updates': 220, 'transitions': 230}
    assert resumed.checkpoint(final=True) is None       # a clean stop: nothing lost next time
    assert Learner.resume(tmp_path, 1.0).lost_since_checkpoint(resumed=True) is None


@pytest.mark.parametrize('content, says', [
    (b'', 'the file is empty'),
    (bytes(range(256)) * 4, 'other than tensors'),
    (b'PK\x03\x04' + b'\x00' * 60, 'truncated or corrupted'),
])
def test_an_unreadable_checkpoint_says_why_in_one_line_never_to_drop_weights_only(content, says):
    """Issue 44.11: torch's own text advised weights_only=False, which would run a file's code."""
    import pickle

    from policies.files.checkpoint import from_bytes

    class Payload:
        def __reduce__(self):
            return (print, ('ran code from a checkpoint',))
    for data, expected in ((content, says), (pickle.dumps(Payload()), 'other than tensors')):
        with pytest.raises(ValueError) as refused:
            from_bytes(data)
        text = str(refused.value)
        assert expected in text and 'weights_only' not in text and len(text.splitlines()) == 1


@pytest.mark.parametrize('content, says', [(b'', 'the file is empty'),
                                           (bytes(range(256)) * 4, 'other than tensors')])
def test_an_unusable_resume_fallback_says_why(tmp_path, content, says):
    """Issue 44.11: a corrupt resume.prev.pt ended in '[Errno 22] Invalid argument'."""
    from ua2mdc_ros.runtime.trainer_files import TrainerFiles
    (tmp_path / 'resume.prev.pt').write_bytes(content)
    with pytest.raises(ValueError) as refused:
        TrainerFiles(tmp_path).load(warn=lambda text: None)
    text = str(refused.value)
    assert 'resume.prev.pt is not a usable resume state' in text and says in text
    assert 'Errno' not in text and len(text.splitlines()) == 1


def test_an_unwritable_checkpoint_dir_is_refused_at_start(tmp_path):
    from ua2mdc_ros.runtime.trainer_files import TrainerFiles
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder')
    with pytest.raises(ValueError, match='cannot be written'):
        TrainerFiles(blocker / 'checkpoints').check_writable()
    TrainerFiles(tmp_path / 'fine').check_writable()
    assert list((tmp_path / 'fine').iterdir()) == []   # the probe leaves nothing behind
