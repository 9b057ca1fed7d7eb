# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The trainer's learner process (ua2mdc_ros.runtime.learner_process), started, without ROS."""

import os
from pathlib import Path
import signal
import time

import numpy as np
from policies.buffer import Transition
from policies.config import TD3Config
import pytest
from ua2mdc_ros.runtime.learner import Learner
from ua2mdc_ros.runtime.learner_process import LearnerProcess
from ua2mdc_ros.runtime.learner_settings import learner_settings

KEY = b'\x07' * 32
HERE = Path(__file__).resolve().parent


def settings(folder, **changes):
    values = {'algorithm': 'td3', 'observation_size': 8, 'action_low': [-1.0, -1.0],
              'action_high': [1.0, 1.0], 'checkpoint_dir': str(folder), 'buffer_size': 5000,
              'publish_every_updates': 100}
    values.update(changes)
    return learner_settings(KEY, **values)


def start(folder, **changes):
    logs = []
    link = LearnerProcess(settings(folder, **changes), lambda: None,
                          lambda level, text: logs.append((level, text)))
    return link, logs


def wait_for(condition, what, timeout=120.0):
    """Wait until condition() holds (the learner runs on another core, at its own pace)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.02)


def transitions(count, start_at=0):
    return [Transition(np.full(8, (start_at + i) % 7, np.float32), np.zeros(2, np.float32),
                       1.0, np.zeros(8, np.float32), False, False) for i in range(count)]


def stats(link):
    return link.status[0] if link.status else {}


def test_a_flood_is_stored_whole_its_updates_counted_and_the_stop_checkpointed(tmp_path):
    """The node never waits on the learner: 3000 transitions sent one by one are all stored."""
    link, logs = start(tmp_path, max_updates_owed=50)
    assert link.facts['lost_at_last_stop'] == {} and link.facts['checkpoint_dir'] == str(tmp_path)
    assert any('training a fresh td3' in text for _, text in logs)
    for index in range(3000):
        link.send(transitions(1, index))
    wait_for(lambda: stats(link).get('transitions') == 3000, 'the flood to be stored')
    wait_for(lambda: stats(link)['updates_owed'] < 1.0, 'the owed updates to be paid')
    final = stats(link)
    learning_starts = TD3Config().learning_starts
    assert final['updates'] + final['updates_owed'] + final['updates_forgone'] == \
        pytest.approx(3000 - learning_starts + 1)
    assert final['updates_forgone'] > 0          # this flood outran a learner capped at 50
    wait_for(lambda: link.learned == 3000, 'every transition to be learned')
    assert link.weights, 'no weights shipped'
    layout, payload, version, _ = link.weights[-1]
    assert version >= 1 and len(payload) > 1000
    assert link.stop() is None
    assert link.process.exitcode == 0
    resumed = Learner.resume(tmp_path, 1.0)
    assert resumed.transitions == 3000 and resumed.agent.num_updates == final['updates']
    assert resumed.lost_since_checkpoint(resumed=True) is None     # a clean stop


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_learner_ends_it_after_its_final_checkpoint(tmp_path, signum):
    """A terminal's Ctrl-C reaches the learner too: it saves, then ends, once."""
    link, _ = start(tmp_path)
    link.send(transitions(400))
    wait_for(lambda: stats(link).get('updates', 0) > 0, 'learning to start')
    os.kill(link.process.pid, signum)
    os.kill(link.process.pid, signum)            # a second one never cuts the save short
    assert link.stopped.wait(120.0)
    assert link.final_failure is None and link.exit_code == 0    # ended, not asked to
    link.process.join(30.0)
    assert link.process.exitcode == 0
    resumed = Learner.resume(tmp_path, 1.0)
    assert resumed.transitions == 400 and resumed.agent.num_updates > 0
    assert link.stop() is None                   # asking again afterwards changes nothing


@pytest.mark.slow
def test_a_start_the_learner_refuses_is_one_line_for_the_node(tmp_path):
    link, _ = start(tmp_path)
    link.send(transitions(200))
    wait_for(lambda: stats(link).get('updates', 0) > 0, 'learning to start')
    assert link.stop() is None
    with pytest.raises(ValueError, match='would overwrite them'):
        start(tmp_path, resume=False)
    with pytest.raises(ValueError, match='cannot be resumed by this trainer'):
        start(tmp_path, observation_size=5)


@pytest.mark.slow
def test_a_killed_node_leaves_no_learner_behind_and_its_learning_is_kept(tmp_path):
    """A kill -9 of the trainer node: its learner notices, writes its checkpoint and ends."""
    import subprocess
    import sys
    script = (
        'import os, sys, time\n'
        f'sys.path[:0] = [{str(HERE)!r}, {str(HERE.parent)!r}]\n'
        'from test_learner_process import start, stats, transitions, wait_for\n'
        'if __name__ == "__main__":\n'
        f'    link, _ = start({str(tmp_path)!r})\n'
        '    link.send(transitions(300))\n'
        '    wait_for(lambda: stats(link).get("updates", 0) > 0, "learning to start")\n'
        '    print(link.process.pid, flush=True)\n'
        '    os.kill(os.getpid(), 9)\n')
    helper = tmp_path / 'node.py'
    helper.write_text(script)
    result = subprocess.run([sys.executable, str(helper)], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == -9, result.stderr
    learner_pid = int(result.stdout.split()[-1])

    def ended():
        try:
            os.kill(learner_pid, 0)
        except ProcessLookupError:
            return True
        return False
    wait_for(ended, 'the orphaned learner to end')
    resumed = Learner.resume(tmp_path, 1.0)
    assert resumed.transitions == 300 and resumed.agent.num_updates > 0


def test_best_pt_is_the_best_training_window_and_its_tracker_resumes(tmp_path):
    """No vehicle validates through ROS: best.pt follows the weaker rule, over restarts."""
    from policies.files.checkpoint import read_checkpoint, read_resume_state
    link, _ = start(tmp_path)
    link.send(transitions(50))
    # episodes 1-10 crash, then none does: the window of 100 ending at episode 110 is clean
    for episode in range(1, 121):
        link.end_episode(crashed=episode <= 10, success=episode > 10)
    wait_for(lambda: any('ending at episode 110, 0 crashes' in text for _, text in link.logs),
             'best.pt of the clean window')
    assert link.stop() is None
    best = read_checkpoint(tmp_path / 'best.pt')
    assert best['metadata']['best_by'] == ('training window: the 100 episodes ending at '
                                           'episode 110 (0 crashes, 100 successes)')
    window = read_resume_state(tmp_path / 'resume.pt')['trainer']['training_window']
    assert window['episodes'] == 120 and window['best']['episode'] == 110
    # resumed, the window goes on from episode 120: a clean episode ties, and keeps 110
    link, _ = start(tmp_path)
    # warmed up first: a learner stopped while warming up is killed, and keeps what it loaded
    wait_for(link.learning.is_set, 'the resumed learner to warm up')
    link.end_episode(crashed=False, success=True)
    assert link.stop() is None
    window = read_resume_state(tmp_path / 'resume.pt')['trainer']['training_window']
    assert window['episodes'] == 121 and window['best']['episode'] == 110
