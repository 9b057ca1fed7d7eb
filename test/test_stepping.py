# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The sim bridge's stepping rules without ROS: a clock given by hand, a real simulated vehicle.

Each test drives `Stepper` as the node does (commands, learned counts, ticks, with times) and
checks what it asks to publish against the rule of sim_bridge/stepping.py's docstring.
"""

import numpy as np
import pytest
from sim_bridge.bridge import make_vehicle, VehicleBridge
from sim_bridge.stepping import DISCOVERY_REPEAT_S, HOLD_LIMIT_S, Stepper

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


def test_an_unknown_mode_is_refused():
    bridge = VehicleBridge(make_vehicle('point_mass'))
    with pytest.raises(ValueError, match=r"one of \('lockstep', 'realtime'\), got 'fast'"):
        Stepper(bridge, 'fast', 0.5, 0, print, print, print)
