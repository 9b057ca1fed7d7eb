# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer's requests to a vehicle (<vehicle>/validation), signed as the weights are.

A request is a std_msgs/String holding one JSON object:

    {"request": "validate", "run": <trainer run>, "id": k, "episodes": V, "seed": S,
     "weights_version": v, "mac": <hex HMAC-SHA256(key, the object without "mac")>}
    {"request": "stop", "run": <trainer run>, "id": k, "reason": "...", "mac": ...}

`validate` asks the vehicle to fly V episodes after its current training episode: those of
sim_bridge.episode_seeds.validation_episodes(V, S). A trainer asks for the validation episodes
(S = VALIDATION_SEED, which a request without "seed" means), `choose_policy --vehicle` for the
selection episodes (S = SELECTION_SEED). `stop` asks the vehicle to end after its
current episode (the trainer's run is safe: `until_safe`). A request changes what the vehicle
flies, so it is signed with the weights key (ua2mdc_ros.wire.weights_auth) and a vehicle
takes a request only once (RequestGate: a (run, id) newer than the last it took): a peer on
the domain can neither make one up nor replay an old one.
"""

import hashlib
import hmac
import json
from typing import Optional, Tuple

from sim_bridge.episode_seeds import VALIDATION_SEED
from ua2mdc_ros.wire.interface import InterfaceError, MAX_EVENT_INTEGER

REQUEST_KINDS = ('validate', 'stop')
MAX_REQUEST_CHARS = 1024
MAX_VALIDATION_EPISODES = 10_000
MAX_SCENARIO_SEED = 2**31 - 1


def _mac(key: bytes, fields: dict) -> str:
    text = json.dumps(fields, sort_keys=True, separators=(',', ':')).encode()
    return hmac.new(key, text, hashlib.sha256).hexdigest()


def sign_request(key: bytes, kind: str, run: int, request_id: int, **fields) -> str:
    """Return the signed request's text."""
    if kind not in REQUEST_KINDS:
        raise ValueError(f'request must be one of {REQUEST_KINDS}, got {kind!r}')
    body = {'request': kind, 'run': int(run), 'id': int(request_id), **fields}
    return json.dumps({**body, 'mac': _mac(key, body)}, sort_keys=True)


def _integer(value, low: int, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def verify_request(key: bytes, text: str) -> dict:
    """Return the request (without its mac); InterfaceError if malformed or not signed by key."""
    if not isinstance(text, str) or len(text) > MAX_REQUEST_CHARS:
        raise InterfaceError(f'request over {MAX_REQUEST_CHARS} characters, refused')
    try:
        request = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError):
        raise InterfaceError('request is not JSON') from None
    if not isinstance(request, dict) or request.get('request') not in REQUEST_KINDS:
        raise InterfaceError(f"request needs 'request': one of {', '.join(REQUEST_KINDS)}")
    mac = request.pop('mac', None)
    if not isinstance(mac, str) or not hmac.compare_digest(mac, _mac(key, request)):
        raise InterfaceError("request not signed with the weights key (copy the trainer's "
                             'key to this vehicle: weights_key_file)')
    if not (_integer(request.get('run'), 0, 2**63) and
            _integer(request.get('id'), 0, MAX_EVENT_INTEGER)):
        raise InterfaceError('request needs integer run and id')
    if request['request'] == 'validate':
        episodes = request.get('episodes')
        if not (_integer(episodes, 2, MAX_VALIDATION_EPISODES) and episodes % 2 == 0):
            raise InterfaceError(f'validate needs an even number of episodes, 2 to '
                                 f'{MAX_VALIDATION_EPISODES}')
        if not _integer(request.get('weights_version'), 0, MAX_EVENT_INTEGER):
            raise InterfaceError('validate needs an integer weights_version')
        request.setdefault('seed', VALIDATION_SEED)
        if not _integer(request['seed'], 0, MAX_SCENARIO_SEED):
            raise InterfaceError(f'validate needs an integer seed, 0 to {MAX_SCENARIO_SEED}')
    return request


class RequestGate:
    """A vehicle's side: take each signed request once, in order; count what it refuses."""

    def __init__(self, key: Optional[bytes]):
        self.key = key
        self.last: Optional[Tuple[int, int]] = None   # (run, id) of the last request taken
        self.refused = 0

    def accept(self, text: str) -> dict:
        """Return the request; InterfaceError (counted) if unsigned, malformed or not newer."""
        try:
            if self.key is None:
                raise InterfaceError('no weights key on this vehicle: requests refused')
            request = verify_request(self.key, text)
            order = (request['run'], request['id'])
            if self.last is not None and order <= self.last:
                raise InterfaceError(f'request {order} is not newer than the last taken '
                                     f'{self.last} (a replay?)')
        except InterfaceError:
            self.refused += 1
            raise
        self.last = order
        return request
