# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Validation through ROS, ROS-free: the trainer's side and the policy's side of it.

The protocol (README "Your own vehicle"):
1. A vehicle that can fly validation episodes says `"can_validate": true` in its start events.
2. Every `validate_every` training episodes the trainer's learner pays its owed updates, ships
   those weights (version v) and holds further shipments; the trainer then sends that vehicle
   a signed request (ua2mdc_ros.wire.validation_request): V episodes, weights version v.
3. After its current training episode the vehicle flies the V episodes of
   sim_bridge.episode_seeds.validation_episodes(V, the request's seed) (the first half in its
   normal conditions, the second in its hardest), sends no transitions for them, and marks
   their start and end events with `validation` (the request's id), `validation_episode`,
   `validation_episodes`, `scenario`, `seed` and `weights_version`. Then it goes back to
   training.
4. Its policy, on such a start event, decides deployed (no shield), seeds its candidates' noise
   by the episode's seed (as `train --validate-every` does) and holds its weights till the
   validation's end (`PolicyValidation`).
5. The trainer scores the V end events by the one rule (ua2mdc_ros.runtime.validation_rule),
   after checking that every deployed decision it heard from that vehicle meanwhile flew
   version v (`TrainerValidation`); the learner keeps best.pt, writes validation.csv and
   ships again.
A validation that goes wrong (the vehicle goes silent, goes back to training before its end,
flies other weights or other episodes) is void: said, counted, not scored, and shipping
resumes. `choose_policy --vehicle` follows its selection flights with the same TrainerValidation,
asking for the selection episodes (sim_bridge.episode_seeds.SELECTION_SEED) instead.
"""

from dataclasses import dataclass, field
import time
from typing import Dict, Optional, Tuple

import numpy as np
from sim_bridge.episode_seeds import validation_episodes, VALIDATION_SEED
from ua2mdc_ros.runtime.validation_rule import ScenarioScore, Validation
from ua2mdc_ros.wire.validation_request import sign_request

VALIDATION_SILENCE_S = 60.0    # a validation's vehicle silent this long: the validation is void
TRAINING_STARTS_ALLOWED = 2    # training episodes a vehicle may begin before it takes a request
# ... and the time it has to take it in. The request is not latched: one sent before the
# vehicle's reader has matched the asker's writer is lost, and that match can come seconds
# after the asker sees the reader (discovery is not symmetric), in which a point mass begins
# three episodes. A request called lost before this is asked again into the same gap.
REQUEST_DELIVERY_S = 10.0


@dataclass
class ValidationFlight:
    """One validation asked of one vehicle, and what has come back of it."""

    request_id: int
    vehicle: str
    episodes: int
    weights_version: int
    training_episode: int          # training episodes the learner had counted when it asked
    last_heard: float              # monotonic; first: when it was asked
    seed: int = VALIDATION_SEED    # its episodes: validation_episodes(episodes, seed)
    began: bool = False
    began_at: float = 0.0          # when its first episode began (monotonic)
    training_starts: int = 0       # training episodes the vehicle began since the request
    outcomes: Dict[int, Tuple[bool, bool, float]] = field(default_factory=dict)
    deployed_decisions: int = 0
    foreign_decisions: int = 0     # deployed decisions heard with other weights
    plan: list = field(init=False, repr=False)   # [(scenario, seed)] asked: from the two above
    asked_at: float = field(init=False)

    def __post_init__(self):
        self.plan = validation_episodes(self.episodes, self.seed)
        self.asked_at = self.last_heard

    def asked_episode(self, index) -> Optional[Tuple[str, int]]:
        """Return the (scenario, seed) of episode `index` of the request (None: no such one)."""
        if not isinstance(index, int) or isinstance(index, bool) or \
                not 0 <= index < self.episodes:
            return None
        return self.plan[index]

    def score(self) -> Validation:
        """Score the two halves (validation_episodes' order) by the rule's ScenarioScore."""
        half = self.episodes // 2
        scores = []
        for part in (range(half), range(half, self.episodes)):
            crashed, success, returns = zip(*(self.outcomes[i] for i in part))
            scores.append(ScenarioScore(int(sum(crashed)), int(sum(success)),
                                        float(np.mean(returns))))
        return Validation(self.training_episode, half, *scores)


@dataclass
class WeightsUnderTest:
    """A validation's weights, kept till it is scored (and over a restart while it flies)."""

    request_id: int
    training_episode: int     # training episodes counted when it was asked: its row's episode
    version: int              # the weights version it flies
    updates: int
    shipped: bytes            # the weights message's body
    policy: bytes             # best.pt's, should they be the best


class TrainerValidation:
    """The trainer's side: one validation in flight at a time, asked, followed and scored."""

    def __init__(self, key: bytes, run: int):
        self.key, self.run = key, run
        self.flight: Optional[ValidationFlight] = None
        self.can_validate: Dict[str, bool] = {}    # vehicle -> what its last start said
        self.last_id = 0
        self.requested = self.scored = self.void = 0
        self.events_ignored = 0   # validation events of no validation in flight (counted)

    def note_start(self, vehicle: str, event: dict) -> Optional[str]:
        """Take a training start event; -> a line to log when the vehicle's ability is new."""
        able = event.get('can_validate') is True
        known = self.can_validate.get(vehicle)
        self.can_validate[vehicle] = able
        if known == able:
            return None
        if able:
            return f'{vehicle} flies validation episodes: best.pt by validation'
        return (f'{vehicle} cannot fly validation episodes (its start events do not say '
                '"can_validate": true): best.pt by the weaker rule unless another vehicle does')

    def ask(self, request_id: int, vehicle: str, episodes: int, weights_version: int,
            training_episode: int, now: Optional[float] = None,
            seed: int = VALIDATION_SEED) -> str:
        """Begin following a validation; -> the signed request to send to its vehicle."""
        now = time.monotonic() if now is None else now
        self.flight = ValidationFlight(request_id, vehicle, episodes, weights_version,
                                       training_episode, now, seed)
        self.requested += 1
        self.last_id = max(self.last_id, request_id)
        return sign_request(self.key, 'validate', self.run, request_id, episodes=episodes,
                            seed=seed, weights_version=weights_version)

    def stop_request(self, reason: str) -> str:
        """Return the signed request that asks the vehicles to stop after their episode."""
        self.last_id += 1
        return sign_request(self.key, 'stop', self.run, self.last_id, reason=reason)

    def on_event(self, vehicle: str, event: dict, now: Optional[float] = None):
        """
        Take a vehicle's episode event.

        -> ('scored', flight, Validation), ('void', flight, why), or None (nothing decided).
        """
        now = time.monotonic() if now is None else now
        flight = self.flight
        if 'validation' not in event:
            if flight is None or vehicle != flight.vehicle or event['event'] not in ('start',
                                                                                     'stop'):
                return None
            if event['event'] == 'stop':
                return self.end('void', 'its vehicle stopped before the validation ended')
            flight.training_starts += 1
            if flight.began:
                return self.end('void', 'its vehicle began a training episode before the '
                                        'validation ended (restarted?)')
            if flight.training_starts > TRAINING_STARTS_ALLOWED and \
                    now - flight.asked_at >= REQUEST_DELIVERY_S:
                return self.end('void', f'its vehicle began {flight.training_starts} training '
                                        'episodes without flying it (request lost?)')
            return None
        if flight is None or vehicle != flight.vehicle or event['validation'] != flight.request_id:
            self.events_ignored += 1   # a request of a trainer before a restart, or a peer's
            return None
        flight.last_heard = now
        if event['event'] == 'start':
            if not flight.began:
                flight.began, flight.began_at = True, now
            if event.get('validation_episodes') != flight.episodes or \
                    event.get('weights_version') != flight.weights_version:
                return self.end('void', 'its vehicle flies another validation than was asked '
                                        f'({event.get("validation_episodes")} episodes, weights '
                                        f'{event.get("weights_version")})')
            index = event.get('validation_episode')
            asked = flight.asked_episode(index)
            if asked is None or (event.get('scenario'), event.get('seed')) != asked:
                return self.end('void', f'its vehicle flies other episodes than were asked '
                                        f'(episode {index}: {event.get("scenario")}, seed '
                                        f'{event.get("seed")}; asked: {asked})')
        elif event['event'] == 'end':
            index = event.get('validation_episode')
            if flight.asked_episode(index) is None:
                return self.end('void', f'an end event names validation episode {index}')
            flight.outcomes[index] = (event.get('outcome') == 'crashed',
                                      event.get('success') is True,
                                      float(event.get('return') or 0.0))
            if len(flight.outcomes) == flight.episodes:
                if flight.foreign_decisions:
                    return self.end('void', f'{flight.foreign_decisions} of its '
                                            f'{flight.deployed_decisions} deployed decisions '
                                            'flew other weights than those under test')
                return self.end('scored', flight.score())
        return None

    def on_decision(self, vehicle: str, weights_version: int, explore: bool) -> None:
        """Take a decision the vehicle's policy published (its `uncertainty`)."""
        flight = self.flight
        # exploring decisions are training ones: at the boundary one may arrive late
        if flight is None or not flight.began or vehicle != flight.vehicle or explore:
            return
        flight.deployed_decisions += 1
        flight.foreign_decisions += int(weights_version != flight.weights_version)

    def check(self, now: Optional[float] = None):
        """-> ('void', flight, why) when the vehicle has been silent too long, else None."""
        now = time.monotonic() if now is None else now
        if self.flight is not None and now - self.flight.last_heard > VALIDATION_SILENCE_S:
            return self.end('void', f'its vehicle was silent for {VALIDATION_SILENCE_S:.0f} s')
        return None

    def end(self, verdict: str, what):
        flight, self.flight = self.flight, None
        if verdict == 'scored':
            self.scored += 1
        else:
            self.void += 1
        return verdict, flight, what

    def status_values(self) -> dict:
        return {'validations_requested': self.requested, 'validations_scored': self.scored,
                'validations_void': self.void,
                'validation_events_ignored': self.events_ignored,
                'validation_in_flight': self.flight.request_id if self.flight is not None else 0}


class PolicyValidation:
    """
    The policy's side: deployed, seeded decisions while its vehicle flies a validation.

    What draws the candidates (torch's generator, or an ONNX policy's rng) is seeded by each
    validation episode's seed and given back to its state from before the validation at its
    end, so a validation changes nothing of the training decisions around it.
    """

    def __init__(self):
        self.validation_id: Optional[int] = None     # the validation being flown
        self.random_state_before = None
        self.episodes = 0
        self.version_mismatches = 0       # validation episodes begun on other weights

    def begin_episode(self, agent, event: dict, weights_version: int) -> Optional[str]:
        """Take a validation episode's start event; -> a line to log, or None."""
        said = None
        if self.validation_id != event['validation']:
            self.end(agent)
            self.validation_id = event['validation']
            self.random_state_before = decision_random_state(agent)
            said = (f'validation {self.validation_id}: deployed decisions, weights version '
                    f'{weights_version} held till its end')
        self.episodes += 1
        asked = event.get('weights_version', weights_version)
        if asked != weights_version:
            self.version_mismatches += 1
        if asked != weights_version and said is not None:   # said once per validation
            said = (f'validation {self.validation_id} is of weights version {asked}, this '
                    f'policy flies {weights_version}: the trainer will not score it')
        seed_decisions(agent, event.get('seed', 0))
        return said

    def end(self, agent) -> Optional[str]:
        """End the validation being flown (if any); -> a line to log, or None."""
        if self.validation_id is None:
            return None
        said = f'validation {self.validation_id} over'
        set_decision_random_state(agent, self.random_state_before)
        self.validation_id, self.random_state_before = None, None
        return said

    def status_values(self) -> dict:
        return {'validating': self.validation_id is not None, 'validation_episodes': self.episodes,
                'validation_version_mismatches': self.version_mismatches}


def decision_random_state(agent):
    """Return the state of what draws a policy's candidates."""
    rng = getattr(agent, 'rng', None)
    if isinstance(rng, np.random.Generator):
        return rng.bit_generator.state
    import torch
    return torch.get_rng_state()


def set_decision_random_state(agent, state) -> None:
    rng = getattr(agent, 'rng', None)
    if isinstance(rng, np.random.Generator):
        rng.bit_generator.state = state
    else:
        import torch
        torch.set_rng_state(state)


def seed_decisions(agent, seed: int) -> None:
    """Seed what draws the candidates, as ua2mdc_ros.tools.evaluate does per episode."""
    rng = getattr(agent, 'rng', None)
    if isinstance(rng, np.random.Generator):
        agent.rng = np.random.default_rng(seed)
    else:
        import torch
        torch.manual_seed(seed)
