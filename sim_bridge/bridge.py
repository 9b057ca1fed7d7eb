# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The simulator side of the sim_bridge node, ROS-free: episodes, commands, fallbacks.

`VehicleBridge.step(command)` advances a simulated vehicle (the windy lander, or the point
mass: VEHICLES) one step and returns what the node must publish: the next observation, the
transition, and episode events. When to call step is sim_bridge/stepping.py's `Stepper`.

On a trainer's request (`request_validation`) the bridge flies validation episodes after its
current training episode: the episodes of sim_bridge.episode_seeds.validation_episodes, each
on an env of its own scenario, so the training episodes that follow are those it would have
flown anyway. Their steps are no training data: no transition is sent for them. Their start and
end events say `validation` (the request's id) and which episode of it they are.

A validation may fall due at the vehicle's last training episode (`train --validate-every`
flies one there), but the trainer can ask only once that episode's end has reached it. So a
bridge that can fly validations, with a trainer that may ask (`word_expected`), marks that end
event `"last": true` and waits for the trainer's word before it finishes: a validation request
(flown, then it finishes) or a stop request. `take_word` says what follows; the stepper gives
up waiting after a while (`give_up_word`).
"""

from typing import Callable, List, NamedTuple, Optional

import numpy as np
from policies.limits import within_bounds
from sim_bridge.episode_seeds import validation_episodes, VALIDATION_SEED
from sim_bridge.point_mass import PointMass
from sim_bridge.windy_lander import WindyLunarLander

VEHICLES = ('lander', 'point_mass')


def make_vehicle(vehicle: str = 'lander', scenario: str = 'variable',
                 wind_power: Optional[float] = None, turbulence_power: Optional[float] = None):
    """Return the simulated vehicle's gymnasium env; the wind settings apply to the lander only."""
    if vehicle == 'lander':
        return WindyLunarLander(scenario, wind_power, turbulence_power)
    if vehicle == 'point_mass':
        return PointMass()
    raise ValueError(f'vehicle must be one of {VEHICLES}, got {vehicle!r}')


class StepOutput(NamedTuple):
    observation: np.ndarray            # to publish next (the new episode's first one after an end)
    transition: Optional[tuple]        # (obs, action, reward, next_obs, terminated, truncated);
    #                                    None in a validation episode: not training data
    events: List[dict]                 # episode 'end' and, if another episode follows, 'start'
    finished: bool                     # the episode limit has been reached (or a stop asked)
    seq: int                           # the transition's number: 0, 1, 2, ... since the start


class VehicleBridge:
    """
    One simulated vehicle.

    Its env reports each episode's end in info ('outcome', 'episode_return', 'episode_steps',
    'success'); the lander's also its wind conditions.
    """

    def __init__(self, env, seed: int = 0, episode_limit: int = 0, fallback_command=None,
                 validation_env: Optional[Callable[[str], object]] = None):
        self.env = env
        self.flying = env               # the env of the current episode
        # scenario -> the env validation episodes of that scenario fly (None: no validation)
        self.validation_env = validation_env
        self.validation_envs: dict = {}
        self.pending_validation: Optional[dict] = None   # requested, begins at the next start
        self.validation: Optional[dict] = None           # being flown
        self.validation_episodes_flown = 0
        self.stop_reason: Optional[str] = None           # asked to stop after this episode
        # after its last training episode: whether a trainer may ask for a validation there
        self.word_expected: Callable[[], bool] = lambda: False
        self.awaiting_word = False      # its last episode is flown; a request or stop is next
        self.last_marked = False        # an end event has said "last" (once per bridge)
        self.word_missed = False        # it finished without that word (a fallback)
        self.action_low = self.env.action_space.low.astype(np.float32)
        self.action_high = self.env.action_space.high.astype(np.float32)
        if fallback_command is None or len(fallback_command) == 0:
            fallback_command = (self.action_low + self.action_high) / 2
        self.fallback_command = self.check_command(fallback_command)
        self.seed = seed
        self.episode_limit = episode_limit
        self.episode = 0
        self.fallbacks = 0            # commands replaced by the fallback (timeout), total
        self.rejected_commands = 0    # malformed commands, total
        self.transitions = 0          # sent, total: the next transition's seq
        self.observation: Optional[np.ndarray] = None
        self.start_info: dict = {}

    @property
    def observation_size(self) -> int:
        return int(self.env.observation_space.shape[0])

    def check_command(self, command) -> np.ndarray:
        """Raise ValueError unless the command has the right size, is finite and in bounds."""
        array = np.asarray(command, dtype=np.float32).reshape(-1)
        if array.shape != self.action_low.shape:
            raise ValueError(f'command must have {self.action_low.size} values, got {array.size}')
        if not np.all(np.isfinite(array)):
            raise ValueError(f'command has non-finite values: {array.tolist()}')
        if not within_bounds(array, self.action_low, self.action_high):
            raise ValueError(f'command {array.tolist()} outside bounds '
                             f'{self.action_low.tolist()}..{self.action_high.tolist()}')
        return array

    @property
    def can_validate(self) -> bool:
        return self.validation_env is not None

    def request_validation(self, request_id: int, episodes: int, weights_version: int,
                           seed: int = VALIDATION_SEED) -> bool:
        """
        Fly episodes validation_episodes(episodes, seed) after the current one.

        False if a validation is asked or flying already.
        """
        if not self.can_validate or self.validation is not None or \
                self.pending_validation is not None:
            return False
        self.pending_validation = {'id': int(request_id), 'weights_version': int(weights_version),
                                   'plan': validation_episodes(int(episodes), int(seed)),
                                   'index': 0}
        return True

    def request_stop(self, reason: str) -> None:
        """Finish after the current episode."""
        self.stop_reason = reason

    def start_episode(self) -> dict:
        """Reset for the next episode (a validation one while one is due); -> the 'start' event."""
        if self.validation is None and self.pending_validation is not None:
            self.validation, self.pending_validation = self.pending_validation, None
        if self.validation is not None:
            return self.start_validation_episode()
        seed = self.seed if self.episode == 0 else None  # later episodes continue the env RNG
        self.flying = self.env
        self.observation, info = self.env.reset(seed=seed)
        self.episode += 1
        self.start_info = {'episode': self.episode,
                           **{k: info[k] for k in ('wind_power', 'turbulence_power') if k in info}}
        return {'event': 'start', **self.start_info, **self.declaration()}

    def start_validation_episode(self) -> dict:
        validation = self.validation
        scenario, seed = validation['plan'][validation['index']]
        if scenario not in self.validation_envs:
            self.validation_envs[scenario] = self.validation_env(scenario)
        self.flying = self.validation_envs[scenario]
        self.observation, info = self.flying.reset(seed=seed)
        self.start_info = {'episode': self.episode, 'validation': validation['id'],
                           'validation_episode': validation['index'],
                           'validation_episodes': len(validation['plan']),
                           'scenario': scenario, 'seed': seed,
                           'weights_version': validation['weights_version'],
                           **{k: info[k] for k in ('wind_power', 'turbulence_power') if k in info}}
        return {'event': 'start', **self.start_info, **self.declaration()}

    def declaration(self) -> dict:
        """Declare the vehicle's sizes (a trainer refuses a vehicle it cannot learn from)."""
        return {'observation_size': self.observation_size,
                'action_low': self.action_low.tolist(),
                'action_high': self.action_high.tolist(), 'can_validate': self.can_validate}

    def step(self, command: Optional[np.ndarray]) -> StepOutput:
        """Apply a checked command, or the fallback when command is None (timeout)."""
        if command is None:
            self.fallbacks += 1
            command = self.fallback_command
        obs = self.observation
        next_obs, reward, terminated, truncated, info = self.flying.step(command)
        validating = self.validation is not None
        transition = None if validating else \
            (obs, command, float(reward), next_obs, bool(terminated), bool(truncated))
        events: List[dict] = []
        finished = False
        if terminated or truncated:
            end = {'event': 'end', **self.start_info, 'outcome': info['outcome'],
                   'return': info['episode_return'], 'steps': info['episode_steps'],
                   'success': info['success'], 'fallbacks': self.fallbacks}
            events.append(end)
            if validating:
                self.validation_episodes_flown += 1
                self.validation['index'] += 1
                if self.validation['index'] == len(self.validation['plan']):
                    self.validation = None
            limit_reached = (self.validation is None and self.pending_validation is None and
                             0 < self.episode_limit <= self.episode)
            if limit_reached and not validating and self.stop_reason is None and \
                    self.can_validate and not self.last_marked and self.word_expected():
                end['last'] = self.last_marked = self.awaiting_word = True
            finished = self.stop_reason is not None or limit_reached and not self.awaiting_word
            if not finished and not self.awaiting_word:
                events.append(self.start_episode())
        else:
            self.observation = next_obs
        seq = self.transitions
        if transition is not None:
            self.transitions += 1
        return StepOutput(self.observation, transition, events, finished, seq)

    def take_word(self) -> Optional[StepOutput]:
        """
        While awaiting the word after the last episode: -> what follows it, once one came.

        The validation's first start event, or finished (a stop request). None: no word yet.
        """
        if not self.awaiting_word or self.stop_reason is None and self.pending_validation is None:
            return None
        self.awaiting_word = False
        if self.stop_reason is not None:
            return StepOutput(self.observation, None, [], True, self.transitions)
        start = self.start_episode()
        return StepOutput(self.observation, None, [start], False, self.transitions)

    def give_up_word(self, reason: str) -> StepOutput:
        """Finish without the trainer's word (it did not come in time); -> the finished step."""
        self.awaiting_word, self.stop_reason, self.word_missed = False, reason, True
        return StepOutput(self.observation, None, [], True, self.transitions)

    def odometry(self):
        """
        Pose and velocity of the vehicle.

        (x, y, angle, vx, vy, angular velocity) of the vehicle (the lander's hull in Box2D
        world units).
        """
        if hasattr(self.flying, 'odometry'):
            return self.flying.odometry()
        body = self.flying.unwrapped.lander
        return (float(body.position.x), float(body.position.y), float(body.angle),
                float(body.linearVelocity.x), float(body.linearVelocity.y),
                float(body.angularVelocity))

    def close(self) -> None:
        for env in (self.env, *self.validation_envs.values()):
            env.close()


class TrainerPacing:
    """
    Lock-step pacing.

    Hold the next observation while more than `max_unlearned` of the transitions sent still await
    the trainer's updates (0: never hold).

    The trainer reports how many of this vehicle's transitions it has learned from since *it*
    started (<vehicle>/learned). Until its first report nothing is held (no trainer may be
    listening: the demo), and the trainer stores every transition whatever the pace; what was
    sent before that first report is not waited for. Either side can restart on its own, so
    the report is read as a count from an anchor: whenever it cannot belong to our count (it
    fell, or it exceeds what we have sent) the anchor moves so that nothing counts as
    outstanding at that moment.
    """

    def __init__(self, max_unlearned: int):
        if max_unlearned < 0:
            raise ValueError(f'max_unlearned must be >= 0, got {max_unlearned}')
        self.max_unlearned = int(max_unlearned)
        self.sent = 0
        self.reported: Optional[int] = None
        self.anchor = 0
        self.trainer_gone = False   # gave up waiting; pacing resumes at the next report
        # the vehicle's policy deploys (its decisions say explore 0): nothing trains from this
        # vehicle, so no trainer's report holds it, a stray one's included (issue 44.5)
        self.policy_deploys = False

    def on_sent(self) -> None:
        self.sent += 1

    def on_learned(self, reported: int) -> None:
        reported = int(reported)
        if self.reported is None or self.trainer_gone or reported < self.reported or \
                reported - self.anchor > self.sent:
            # (the first report: what was sent before the trainer listened never reaches it;
            # back from silence; or restarted): nothing counts as outstanding at this moment
            self.anchor = reported - self.sent
        self.trainer_gone = False
        self.reported = reported

    @property
    def unlearned(self) -> int:
        learned = 0 if self.reported is None else self.reported - self.anchor
        return self.sent - learned

    def on_policy_mode(self, explores: bool) -> None:
        """Take the mode the vehicle's policy decides in (its `uncertainty`'s explore)."""
        self.policy_deploys = not explores

    def behind(self) -> bool:
        return bool(self.max_unlearned) and self.reported is not None and \
            not self.trainer_gone and not self.policy_deploys and \
            self.unlearned > self.max_unlearned

    def give_up_waiting(self) -> None:
        """
        Stop waiting for a trainer that went silent.

        Count everything sent so far as learned, and step at full rate (no more holds) until the
        trainer reports again.
        """
        self.reported = self.reported or 0
        self.anchor = self.reported - self.sent
        self.trainer_gone = True
