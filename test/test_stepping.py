# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The sim bridge's stepping rules without ROS: a clock given by hand, a real simulated vehicle.

Each test drives `Stepper` as the node does (commands, learned counts, ticks, with times) and
checks what it asks to publish against the rule of sim_bridge/stepping.py's docstring.
"""

import numpy as np
import pytest
from sim_bridge.bridge import make_vehicle, StepOutput, VehicleBridge
from sim_bridge.stepping import DISCOVERY_REPEAT_S, HOLD_LIMIT_S, Stepper, WORD_LIMIT_S

ENGINES = np.array([0.5, 0.0], dtype=np.float32)


class Published:
    """What the stepper asked the node to publish, in order."""

    def __init__(self):
        self.sent = []        # ('observation', array) or ('step', StepOutput)
        self.warnings = []

    def observations(self):
        return [item for kind, item in self.sent if kind == 'observation']

    def steps(self):
        return [item for kind, item in self.sent if kind == 'step']


def stepper(mode='lockstep', max_unlearned=0, episodes=0, timeout=0.5):
    bridge = VehicleBridge(make_vehicle('lander'), seed=3, episode_limit=episodes,
                           fallback_command=[0.0, 0.0])
    out = Published()
    stepping = Stepper(bridge, mode, timeout, max_unlearned,
                       lambda obs: out.sent.append(('observation', obs.copy())),
                       lambda step: out.sent.append(('step', step)), out.warnings.append)
    bridge.start_episode()
    stepping.start(now=0.0)
    return stepping, bridge, out


def test_lockstep_steps_once_per_answering_command():
    stepping, bridge, out = stepper()
    assert len(out.observations()) == 1 and not out.steps()
    stepping.on_command(ENGINES, now=0.01)
    assert len(out.steps()) == 1 and len(out.observations()) == 2
    # the step answered the first observation, with this command
    first = out.observations()[0]
    obs, action, *_ = out.steps()[0].transition
    assert np.array_equal(obs, first) and np.array_equal(action, ENGINES)
    stepping.on_command(ENGINES, now=0.02)   # answers the second observation
    stepping.on_tick(now=0.03)               # nothing due
    assert len(out.steps()) == 2 and bridge.fallbacks == 0


def test_the_first_observation_repeats_until_the_policy_answers():
    stepping, _, out = stepper()
    stepping.on_tick(now=DISCOVERY_REPEAT_S - 0.01)
    assert len(out.observations()) == 1
    stepping.on_tick(now=DISCOVERY_REPEAT_S + 0.01)
    repeated = out.observations()
    assert len(repeated) == 2 and np.array_equal(repeated[0], repeated[1]) and not out.steps()
    stepping.on_tick(now=10.0)               # never a fallback before the first answer
    assert not out.steps()


def test_a_silent_policy_gets_the_fallback_after_the_timeout():
    stepping, bridge, out = stepper(timeout=0.5)
    stepping.on_command(ENGINES, now=0.0)
    stepping.on_tick(now=0.4)
    assert len(out.steps()) == 1
    stepping.on_tick(now=0.6)                # 0.6 s since the second observation went out
    assert len(out.steps()) == 2 and bridge.fallbacks == 1
    assert np.array_equal(out.steps()[1].transition[1], [0.0, 0.0])
    assert out.warnings == ['no command within 0.5 s: fallback applied (1 so far)']


def test_realtime_steps_each_tick_with_the_latest_fresh_command():
    stepping, bridge, out = stepper(mode='realtime', timeout=0.5)
    stepping.on_tick(now=0.02)               # no command yet: the flight has not begun
    stepping.on_tick(now=DISCOVERY_REPEAT_S + 0.01)
    assert not out.steps() and len(out.observations()) == 2   # the first one, repeated
    stepping.on_command(ENGINES, now=0.53)
    stepping.on_tick(now=0.54)
    stepping.on_tick(now=0.56)               # the same command, still fresh
    stepping.on_tick(now=1.10)               # 0.57 s old: stale
    actions = [s.transition[1] for s in out.steps()]
    assert [a.tolist() for a in actions] == [ENGINES.tolist(), ENGINES.tolist(), [0.0, 0.0]]
    assert bridge.fallbacks == 1
    stepping.on_command(ENGINES, now=1.11)   # real time never steps on a command itself
    assert len(out.steps()) == 3


def test_paced_lockstep_holds_for_the_trainer_and_releases_on_its_count():
    stepping, _, out = stepper(max_unlearned=2)
    stepping.on_learned(0, now=0.0)          # a trainer reports: pacing engages
    for i in range(3):
        stepping.on_command(ENGINES, now=0.01 * (i + 1))
    # 3 transitions unlearned > 2: the third step's observation is held back
    assert len(out.steps()) == 3 and len(out.observations()) == 3
    stepping.on_command(ENGINES, now=0.05)   # nothing awaits a command while held
    stepping.on_tick(now=0.06)
    assert len(out.steps()) == 3
    stepping.on_learned(1, now=0.07)         # 2 unlearned: released
    assert len(out.observations()) == 4
    stepping.on_command(ENGINES, now=0.08)
    assert len(out.steps()) == 4


def test_a_stray_trainer_never_holds_a_vehicle_whose_policy_deploys():
    """Issue 44.5: any node publishing `learned` paced a deployed vehicle, held it 10 s."""
    stepping, _, out = stepper(max_unlearned=2)
    stepping.on_learned(0, now=0.0)          # a stray trainer reports, and never learns
    for i in range(3):
        stepping.on_command(ENGINES, now=0.01 * (i + 1))
    assert len(out.observations()) == 3      # held: the third step's observation waits
    stepping.on_policy_mode(False, now=0.05)  # the policy's decisions say deploy
    assert len(out.observations()) == 4      # released at once
    for i in range(20):                      # and never held again, whatever is reported
        stepping.on_learned(0, now=0.1 + i)
        stepping.on_command(ENGINES, now=0.1 + i + 0.01)
    assert len(out.steps()) == 23 and len(out.observations()) == 24
    stepping.on_policy_mode(True, now=30.0)  # the policy explores: the trainer paces again
    stepping.on_learned(0, now=30.1)
    stepping.on_command(ENGINES, now=30.2)
    assert len(out.observations()) == 24     # 24 unlearned > 2: held


def test_a_silent_trainer_is_given_up_after_the_hold_limit():
    stepping, _, out = stepper(max_unlearned=1)
    stepping.on_learned(0, now=0.0)
    stepping.on_command(ENGINES, now=0.01)
    stepping.on_command(ENGINES, now=0.02)   # 2 unlearned > 1: held
    assert len(out.observations()) == 2
    stepping.on_tick(now=0.02 + HOLD_LIMIT_S - 0.1)
    assert len(out.observations()) == 2
    stepping.on_tick(now=0.02 + HOLD_LIMIT_S + 0.1)
    assert len(out.observations()) == 3
    assert out.warnings == [f'trainer silent for {HOLD_LIMIT_S} s: stepping on']
    for i in range(5):                       # full rate until the trainer reports again
        stepping.on_command(ENGINES, now=11.0 + i)
    assert len(out.steps()) == 7
    stepping.on_learned(7, now=20.0)         # back: pacing resumes from this count
    stepping.on_command(ENGINES, now=20.1)
    stepping.on_command(ENGINES, now=20.2)
    assert len(out.steps()) == 9 and len(out.observations()) == 9   # the 9th is held


def test_stepping_stops_at_the_episode_limit():
    stepping, bridge, out = stepper(mode='realtime', episodes=1)
    now = 0.0
    while not stepping.finished:
        now += 0.02
        stepping.on_command(ENGINES, now)
        stepping.on_tick(now)
    assert out.steps()[-1].finished and [e['event'] for e in out.steps()[-1].events] == ['end']
    count = len(out.steps())
    stepping.on_tick(now + 1.0)
    assert len(out.steps()) == count


def point_mass_stepper(episodes, word_expected=True):
    """Return a lock-step point mass that flies validations; a trainer may answer its last."""
    bridge = VehicleBridge(make_vehicle('point_mass'), seed=3, episode_limit=episodes,
                           validation_env=lambda scenario: make_vehicle('point_mass', scenario))
    bridge.word_expected = lambda: word_expected
    out, holds = Published(), []
    stepping = Stepper(bridge, 'lockstep', 0.5, 0,
                       lambda obs: out.sent.append(('observation', obs.copy())),
                       lambda step: out.sent.append(('step', step)), out.warnings.append,
                       holds.append)
    out.sent.append(('step', StepOutput(None, None, [bridge.start_episode()], False, 0)))
    stepping.start(now=0.0)
    return stepping, bridge, out, holds


def fly_until(stepping, condition, now=0.0, at_step=None):
    """Answer every observation at once till condition(); -> the time it took (10 ms a step)."""
    steps = 0
    while not condition():
        now += 0.01
        steps += 1
        if at_step is not None and steps == at_step[0]:
            at_step[1]()
        stepping.on_command(np.array([0.5, -0.5], dtype=np.float32), now)
        stepping.on_tick(now)
    return now


def events(out):
    return [event for step in out.steps() for event in step.events]


def test_after_its_last_episode_the_bridge_awaits_the_trainers_word_and_flies_it():
    stepping, bridge, out, holds = point_mass_stepper(episodes=2)
    now = fly_until(stepping, lambda: bridge.awaiting_word)
    ends = [e for e in events(out) if e['event'] == 'end']
    assert [e['episode'] for e in ends] == [1, 2] and [e.get('last') for e in ends] == \
        [None, True]
    assert events(out)[-1]['event'] == 'end' and not stepping.finished   # no episode begun
    sent = len(out.observations())
    stepping.on_tick(now + 1.0)            # no word yet: held, announced, nothing sent
    assert holds and len(out.observations()) == sent and not stepping.finished
    assert bridge.request_validation(1, 4, 0)   # the word: a validation due there
    stepping.on_tick(now + 1.01)
    assert events(out)[-1]['validation'] == 1 and len(out.observations()) == sent + 1
    fly_until(stepping, lambda: stepping.finished, now + 1.01)
    flown = [e for e in events(out) if e['event'] == 'end' and 'validation' in e]
    assert len(flown) == 4 and out.steps()[-1].finished and not bridge.word_missed
    assert sum(bool(e.get('last')) for e in events(out)) == 1
    assert sum(e['event'] == 'start' and 'validation' not in e for e in events(out)) == 2


def test_a_stop_ends_the_wait_at_once_and_no_word_ends_it_after_the_limit():
    stepping, bridge, out, _ = point_mass_stepper(episodes=1)
    now = fly_until(stepping, lambda: bridge.awaiting_word)
    bridge.request_stop('no validation due after its last episode')
    stepping.on_tick(now + 0.01)
    assert stepping.finished and out.steps()[-1].finished and not out.steps()[-1].events
    assert bridge.stop_reason == 'no validation due after its last episode'
    stepping, bridge, out, _ = point_mass_stepper(episodes=1)
    now = fly_until(stepping, lambda: bridge.awaiting_word)
    stepping.on_tick(now + WORD_LIMIT_S)
    assert not stepping.finished
    stepping.on_tick(now + WORD_LIMIT_S + 0.1)
    assert stepping.finished and bridge.word_missed and \
        out.warnings[-1].startswith('no word from the trainer within')
    # the trainer gone (nothing writes requests any more): at once, no warning
    stepping, bridge, out, _ = point_mass_stepper(episodes=1)
    now = fly_until(stepping, lambda: bridge.awaiting_word)
    warned = len(out.warnings)
    bridge.word_expected = lambda: False
    stepping.on_tick(now + 0.01)
    assert stepping.finished and bridge.word_missed and len(out.warnings) == warned
    assert bridge.stop_reason == 'episodes done; no trainer asks any more'


def test_no_wait_without_a_trainer_to_ask_and_a_validation_asked_earlier_is_flown_first():
    stepping, bridge, out, _ = point_mass_stepper(episodes=1, word_expected=False)
    fly_until(stepping, lambda: stepping.finished)
    assert [e['event'] for e in events(out)] == ['start', 'end'] and 'last' not in \
        events(out)[-1]
    # asked during the last episode: flown after it, then the bridge finishes (no "last")
    stepping, bridge, out, _ = point_mass_stepper(episodes=1)
    fly_until(stepping, lambda: stepping.finished,
              at_step=(5, lambda: bridge.request_validation(1, 2, 0)))
    assert [e.get('validation') for e in events(out) if e['event'] == 'end'] == [None, 1, 1]
    assert not any(e.get('last') for e in events(out))


def test_an_unknown_mode_is_refused():
    bridge = VehicleBridge(make_vehicle('point_mass'))
    with pytest.raises(ValueError, match=r"one of \('lockstep', 'realtime'\), got 'fast'"):
        Stepper(bridge, 'fast', 0.5, 0, print, print, print)
