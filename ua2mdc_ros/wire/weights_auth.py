# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Signed weights: only a trainer holding the shared key can change what a policy flies.

A weights message (std_msgs/UInt8MultiArray) has three segments:

    hmac        32 bytes  HMAC-SHA256(key, header)
    header      JSON      {"run": <the trainer run: its first start, ns since the epoch>,
                           "counter": n, "updates": u, "body_sha256": <hex digest of checkpoint>}
    checkpoint  bytes     policies.files.checkpoint format (actor and critics)

The header is signed and names the checkpoint's digest, so a policy checks the signature of a
message in microseconds, on arrival, before it queues anything: a flood of forged messages
never takes the place of a genuine one. The body's digest is checked before it is parsed.
Which signed weights a policy then flies (the run it follows, never untrained or older weights,
never a replay) is ua2mdc_ros.runtime.policy_runtime's rule.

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

from ua2mdc_ros.wire.interface import InterfaceError

WEIGHTS_LABELS = ('hmac', 'header', 'checkpoint')
MAX_HEADER_BYTES = 1024
KEY_BYTES = 32


class WeightsVersion(NamedTuple):
    """Ordered: (run, counter). (0, 0) is whatever a policy started with."""

    run: int
    counter: int


class SignedHeader(NamedTuple):
    """What a verified signature vouches for: the version, its updates, the body's digest."""

    version: WeightsVersion
    updates: int
    body_sha256: str


def default_key_path() -> Path:
    """$ROS_HOME/ua2mdc/weights.key (ROS_HOME defaults to ~/.ros, as for ROS logs)."""
    home = Path(os.environ.get('ROS_HOME', Path.home() / '.ros'))
    return home / 'ua2mdc' / 'weights.key'


def create_key(path: Path) -> bool:
    """Write a fresh random key to `path`, owner-only; False if the file exists already."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:  # another node created it a moment ago
        return False
    with os.fdopen(fd, 'w') as f:
        f.write(secrets.token_hex(KEY_BYTES) + '\n')
    return True


def load_or_create_key(path=None) -> Tuple[bytes, Path, bool]:
    """
    -> (key, its file, whether it was created now).

    The default key file is created on first use with a fresh random key, readable by its owner
    only. A key file named explicitly must exist (a typo never makes a new key: weights signed
    with it would be refused everywhere else). The file must be owner-only and its folder
    writable by its owner only (whoever can replace the file can choose the key).
    """
    created = False
    if path:
        path = Path(path)
        if not path.exists():
            raise ValueError(f'weights key {path} does not exist: copy the key of the trainer '
                             f'there, or create one with python -m ua2mdc_ros.wire.weights_auth '
                             f'{path}')
    else:
        path = default_key_path()
        if not path.exists():
            created = create_key(path)
    if not path.is_file():
        raise ValueError(f'weights key {path} is not a file (a folder?): name the key file')
    if path.stat().st_mode & 0o077:
        raise ValueError(f'weights key {path} is readable by others: chmod 600 {path}')
    if path.parent.stat().st_mode & 0o022:
        raise ValueError(f'weights key {path} lies in a folder others can write to '
                         f'({path.parent}): move it to a folder only its owner can write')
    try:
        key = bytes.fromhex(path.read_text().strip())
    except (ValueError, UnicodeDecodeError):
        raise ValueError(f'weights key {path} is not hex') from None
    if len(key) < 16:
        raise ValueError(f'weights key {path} is too short ({len(key)} bytes, need >= 16)')
    return key, path, created


def _mac(key: bytes, header: bytes) -> bytes:
    return hmac.new(key, header, hashlib.sha256).digest()


def sign_weights(key: bytes, version: WeightsVersion, updates: int,
                 checkpoint_bytes: bytes) -> Tuple[list, bytes]:
    """-> (layout [(label, size)], payload) of a weights message."""
    header = json.dumps({'run': int(version.run), 'counter': int(version.counter),
                         'updates': int(updates),
                         'body_sha256': hashlib.sha256(checkpoint_bytes).hexdigest()},
                        sort_keys=True).encode()
    mac = _mac(key, header)
    layout = list(zip(WEIGHTS_LABELS, (len(mac), len(header), len(checkpoint_bytes))))
    return layout, mac + header + checkpoint_bytes


def verify_header(key: bytes, layout, payload: bytes) -> SignedHeader:
    """
    Check the layout and the header's signature, then read the header (fast: the header only).

    Raises InterfaceError for anything unsigned, wrongly signed or malformed.
    """
    if [label for label, _ in layout] != list(WEIGHTS_LABELS):
        raise InterfaceError(f'weights must be signed: layout {[l for l, _ in layout]!r}, '
                             f'expected {list(WEIGHTS_LABELS)}')
    sizes = [int(size) for _, size in layout]
    if sizes[0] != 32 or not 0 < sizes[1] <= MAX_HEADER_BYTES or sizes[2] < 0 or \
            sum(sizes) != len(payload):
        raise InterfaceError('weights message sizes do not add up')
    mac, header = payload[:32], payload[32:32 + sizes[1]]
    if not hmac.compare_digest(mac, _mac(key, header)):
        raise InterfaceError('weights signature does not verify: not from a trainer holding '
                             'this key (or corrupted)')
    try:
        fields = json.loads(header)
        run, counter, updates = fields['run'], fields['counter'], fields['updates']
        digest = fields['body_sha256']
    except (ValueError, TypeError, KeyError) as error:
        raise InterfaceError(f'weights header unreadable: {error}') from None
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63
               for v in (run, counter, updates)) or not isinstance(digest, str):
        raise InterfaceError('weights header: run, counter and updates must be integers in '
                             '[0, 2^63), body_sha256 a digest')
    return SignedHeader(WeightsVersion(run, counter), updates, digest)


def verify_body(header: SignedHeader, layout, payload: bytes) -> bytes:
    """Return the checkpoint bytes once they match the signed header's digest (InterfaceError)."""
    body = payload[len(payload) - int(layout[2][1]):]
    if not hmac.compare_digest(hashlib.sha256(body).hexdigest(), header.body_sha256):
        raise InterfaceError('weights checkpoint does not match its signed digest '
                             '(corrupted or tampered with)')
    return body


def verify_weights(key: bytes, layout, payload: bytes) -> Tuple[SignedHeader, bytes]:
    """verify_header, then verify_body: -> (header, checkpoint bytes), or InterfaceError."""
    header = verify_header(key, layout, payload)
    return header, verify_body(header, layout, payload)


def main(argv=None) -> int:
    """`python -m ua2mdc_ros.wire.weights_auth PATH`: create a key file (never overwrites one)."""
    import sys
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m ua2mdc_ros.wire.weights_auth PATH (creates a new weights key)',
              file=sys.stderr)
        return 2
    path = Path(argv[0])
    if not create_key(path):
        print(f'weights_auth: {path} exists; not overwritten', file=sys.stderr)
        return 1
    print(f'weights_auth: created {path} (owner-only); copy it to each policy machine')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
