# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
When the sim_bridge node steps its vehicle, ROS-free: lock-step or real-time, holds, repeats.

The node hands `Stepper` what arrives (commands, the trainer's learned counts, timer ticks) with
the time, and the stepper calls back what to publish: `send_observation(observation)` and
`send_step(output)` (a `StepOutput`: the transition and episode events). The rules:
- lock-step: one step per command that answers the observation sent; no command within
  `command_timeout_s` applies the fallback. Until the policy has answered once, the observation
  is repeated every DISCOVERY_REPEAT_S (discovery can match the policy's reader after the
  first observation went out).
- real-time: one step per tick with the latest command, or the fallback when it is older than
  `command_timeout_s`. It begins with the policy's first command (until then the observation
  is repeated, as in lock-step): the first seconds of a flight are no command timeout.
- paced (lock-step, max_unlearned > 0): the next observation is held while the trainer is
  behind (`TrainerPacing`), released when it catches up, or after HOLD_LIMIT_S of trainer
  silence, when the bridge steps on at full rate until the trainer reports again. A hold that
  lasts is announced (`announce_hold(held_s)`) every HOLD_ANNOUNCE_S, so the policy stands by
  instead of taking the quiet for a lost vehicle.
- after the last episode, a bridge awaiting the trainer's word (`VehicleBridge.take_word`) is
  held the same way, announced, till the word comes; it finishes without it once nothing
  writes requests any more (the trainer gone), or after WORD_LIMIT_S, with a warning.
"""

from typing import Callable, Optional, Tuple

import numpy as np
from sim_bridge.bridge import StepOutput, TrainerPacing, VehicleBridge

STEPPING_MODES = ('lockstep', 'realtime')
HOLD_LIMIT_S = 10.0          # a paced bridge waits this long for a silent trainer, then steps on
HOLD_ANNOUNCE_S = 0.1        # a hold this long is announced, and again as often while it lasts
DISCOVERY_REPEAT_S = 0.5     # lock-step: repeat the first observation this often until answered
# a trainer answers a last episode once its learner has taken it in (after the update in hand,
# and, for a validation, the updates owed): seconds; this long is a trainer gone or stalled
WORD_LIMIT_S = 60.0


class Stepper:
    def __init__(self, bridge: VehicleBridge, mode: str, command_timeout_s: float,
                 max_unlearned: int, send_observation: Callable[[np.ndarray], None],
                 send_step: Callable[[StepOutput], None], warn: Callable[[str], None],
                 announce_hold: Callable[[float], None] = lambda held_s: None):
        if mode not in STEPPING_MODES:
            raise ValueError(f'mode must be one of {STEPPING_MODES}, got {mode!r}')
        self.bridge = bridge
        self.lockstep = mode == 'lockstep'
        self.paced = self.lockstep and max_unlearned > 0   # holds for the trainer
        self.command_timeout_s = command_timeout_s
        self.pacing = TrainerPacing(max_unlearned)
        self.send_observation, self.send_step, self.warn = send_observation, send_step, warn
        self.announce_hold = announce_hold
        self.hold_announced = 0.0   # when the current hold was last announced
        self.answered = False                   # has the policy sent any command yet?
        self.finished = False                   # the episode limit has been reached
        self.waiting_since: Optional[float] = None   # lock-step: the observation awaiting its
        self.held: Optional[np.ndarray] = None       # paced: the observation held back
        self.held_since = 0.0
        self.awaiting_since: Optional[float] = None  # the last episode flown: its word awaited
        self.latest_command: Optional[Tuple[np.ndarray, float]] = None   # real-time

    def start(self, now: float) -> None:
        """Send the first episode's first observation (the bridge has started the episode)."""
        self._send(self.bridge.observation, now)

    def on_command(self, command: np.ndarray, now: float) -> None:
        """Take a checked command: lock-step steps on it, real-time keeps it for the next tick."""
        self.answered = True
        if not self.lockstep:
            self.latest_command = (command, now)
        elif self.waiting_since is not None and not self.finished:
            self._advance(command, now)

    def on_learned(self, reported: int, now: float) -> None:
        """Take the trainer's count of this vehicle's transitions learned; release a hold."""
        self.pacing.on_learned(reported)
        if self.held is not None and not self.pacing.behind():
            observation, self.held = self.held, None
            self._send(observation, now)

    def on_policy_mode(self, explores: bool, now: float) -> None:
        """Take the policy's mode: a deploying policy's vehicle is never held for a trainer."""
        self.pacing.on_policy_mode(explores)
        if self.held is not None and not self.pacing.behind():
            observation, self.held = self.held, None
            self._send(observation, now)

    def on_tick(self, now: float) -> None:
        """Step in real time; in lock-step, repeat, time out or give up a hold when due."""
        if self.finished:
            return
        if self.awaiting_since is not None:
            self._await_word(now)
        elif not self.lockstep:
            if not self.answered:
                if now - self.waiting_since > DISCOVERY_REPEAT_S:
                    self._send(self.bridge.observation, now)
                return
            fresh = (self.latest_command is not None
                     and now - self.latest_command[1] <= self.command_timeout_s)
            self._advance(self.latest_command[0] if fresh else None, now)
        elif self.held is not None:
            if now - max(self.held_since, self.hold_announced) >= HOLD_ANNOUNCE_S:
                self.hold_announced = now
                self.announce_hold(now - self.held_since)
            if now - self.held_since > HOLD_LIMIT_S:
                self.warn(f'trainer silent for {HOLD_LIMIT_S} s: stepping on')
                observation, self.held = self.held, None
                self.pacing.give_up_waiting()
                self._send(observation, now)
        elif self.waiting_since is not None:
            waited = now - self.waiting_since
            if not self.answered:
                if waited > DISCOVERY_REPEAT_S:
                    self._send(self.bridge.observation, now)
            elif waited > self.command_timeout_s:
                self._advance(None, now)

    def _advance(self, command: Optional[np.ndarray], now: float) -> None:
        self.waiting_since = None
        if command is None:
            self.warn(f'no command within {self.command_timeout_s} s: fallback applied '
                      f'({self.bridge.fallbacks + 1} so far)')
        output = self.bridge.step(command)
        if output.transition is not None:   # a validation episode's steps are not sent
            self.pacing.on_sent()
        self._go_on(output, now)

    def _go_on(self, output: StepOutput, now: float) -> None:
        """Publish a step, then what follows it: the next observation, held, or nothing."""
        self.send_step(output)
        if output.finished:
            self.finished = True
        elif self.bridge.awaiting_word:
            self.awaiting_since, self.hold_announced = now, 0.0
        elif self.lockstep and self.pacing.behind():
            self.held, self.held_since = output.observation, now   # on_learned releases it
            self.hold_announced = 0.0
        else:
            self._send(output.observation, now)

    def _await_word(self, now: float) -> None:
        output = self.bridge.take_word()
        if output is None and not self.bridge.word_expected():
            output = self.bridge.give_up_word('episodes done; no trainer asks any more')
        elif output is None and now - self.awaiting_since > WORD_LIMIT_S:
            self.warn(f'no word from the trainer within {WORD_LIMIT_S:.0f} s of the last '
                      'episode: finishing')
            output = self.bridge.give_up_word(f'episodes done; no word from the trainer within '
                                              f'{WORD_LIMIT_S:.0f} s')
        if output is None:
            if now - max(self.awaiting_since, self.hold_announced) >= HOLD_ANNOUNCE_S:
                self.hold_announced = now
                self.announce_hold(now - self.awaiting_since)
            return
        self.awaiting_since = None
        self._go_on(output, now)

    def _send(self, observation: np.ndarray, now: float) -> None:
        self.send_observation(observation)
        if self.lockstep or not self.answered:
            self.waiting_since = now
