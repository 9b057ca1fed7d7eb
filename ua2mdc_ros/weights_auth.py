# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Signed weights: only a trainer holding the shared key can change what a policy flies.

A weights message (std_msgs/UInt8MultiArray) has three segments:

    hmac        32 bytes  HMAC-SHA256(key, len(header) as 4 bytes big-endian + header + checkpoint)
    header      JSON      {"run": <the trainer run's start, ns since the epoch>, "counter": n,
                           "updates": u}
    checkpoint  bytes     policies.checkpoint format (actor and critics)

The policy verifies the HMAC (constant time) before it parses anything, then takes only
versions newer than the one it flies: (run, counter) compared in order, so a restarted trainer
(a later run) is always newer and a replayed old message never is.

Why HMAC with a shared key: both ends are our own nodes, one secret file is the whole set-up,
and the standard library has it (no extra crypto package on a vehicle). The key is 32 random
bytes, hex, in `default_key_path()` (created on first use, owner-only permissions), or in the
file named by the nodes' `weights_key_file` parameter. Copy that file to each machine that
runs a policy. Who can read the key can sign weights: keep it like an SSH private key.
"""

import hashlib
import hmac
import json
import os
from pathlib import Path
import secrets
from typing import NamedTuple, Tuple

from ua2mdc_ros.interface import InterfaceError

WEIGHTS_LABELS = ('hmac', 'header', 'checkpoint')
MAX_HEADER_BYTES = 1024
KEY_BYTES = 32


class WeightsVersion(NamedTuple):
    """Ordered: (run, counter). (0, 0) is whatever a policy started with."""

    run: int
    counter: int


def default_key_path() -> Path:
    """$ROS_HOME/ua2mdc/weights.key (ROS_HOME defaults to ~/.ros, as for ROS logs)."""
    home = Path(os.environ.get('ROS_HOME', Path.home() / '.ros'))
    return home / 'ua2mdc' / 'weights.key'


def load_or_create_key(path=None) -> Tuple[bytes, Path, bool]:
    """
    -> (key, its file, whether it was created now).

    A missing key file is created with a fresh random key, readable by its owner only; an existing
    one must be owner-only too.
    """
    path = Path(path) if path else default_key_path()
    created = False
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:  # another node created it a moment ago
            pass
        else:
            with os.fdopen(fd, 'w') as f:
                f.write(secrets.token_hex(KEY_BYTES) + '\n')
            created = True
    if path.stat().st_mode & 0o077:
        raise ValueError(f'weights key {path} is readable by others: chmod 600 {path}')
    text = path.read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f'weights key {path} is not hex') from None
    if len(key) < 16:
        raise ValueError(f'weights key {path} is too short ({len(key)} bytes, need >= 16)')
    return key, path, created


def _mac(key: bytes, header: bytes, body: bytes) -> bytes:
    return hmac.new(key, len(header).to_bytes(4, 'big') + header + body,
                    hashlib.sha256).digest()


def sign_weights(key: bytes, version: WeightsVersion, updates: int,
                 checkpoint_bytes: bytes) -> Tuple[list, bytes]:
    """-> (layout [(label, size)], payload) of a weights message."""
    header = json.dumps({'run': int(version.run), 'counter': int(version.counter),
                         'updates': int(updates)}, sort_keys=True).encode()
    mac = _mac(key, header, checkpoint_bytes)
    layout = list(zip(WEIGHTS_LABELS, (len(mac), len(header), len(checkpoint_bytes))))
    return layout, mac + header + checkpoint_bytes


def verify_weights(key: bytes, layout, payload: bytes) -> Tuple[WeightsVersion, bytes]:
    """
    Check the signature first, then the header.

    -> (version, checkpoint bytes). Raises InterfaceError for anything unsigned, wrongly signed or
    malformed.
    """
    if [label for label, _ in layout] != list(WEIGHTS_LABELS):
        raise InterfaceError(f'weights must be signed: layout {[l for l, _ in layout]!r}, '
                             f'expected {list(WEIGHTS_LABELS)}')
    sizes = [int(size) for _, size in layout]
    if sizes[0] != 32 or not 0 < sizes[1] <= MAX_HEADER_BYTES or sizes[2] < 0 or \
            sum(sizes) != len(payload):
        raise InterfaceError('weights message sizes do not add up')
    mac, header = payload[:32], payload[32:32 + sizes[1]]
    body = payload[32 + sizes[1]:]
    if not hmac.compare_digest(mac, _mac(key, header, body)):
        raise InterfaceError('weights signature does not verify: not from a trainer holding '
                             'this key (or corrupted)')
    try:
        fields = json.loads(header)
        run, counter = fields['run'], fields['counter']
    except (ValueError, TypeError, KeyError) as error:
        raise InterfaceError(f'weights header unreadable: {error}') from None
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63
               for v in (run, counter)):
        raise InterfaceError('weights header: run and counter must be integers in [0, 2^63)')
    return WeightsVersion(run, counter), body
