# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The weights a policy takes, and why it refuses the others.

The rule itself is PolicyRuntime's (check_header, check_version: docs/SECURITY.md); here are
its refusals, each counted on /diagnostics, and the size bound a weights message must meet.
"""

from typing import NamedTuple

from ua2mdc_ros.wire.weights_auth import WeightsVersion


class PreparedWeights(NamedTuple):
    """Weights verified, parsed and built, ready to fly (PolicyRuntime.install)."""

    agent: object
    version: WeightsVersion
    updates: int


class WeightsRefused(ValueError):
    """Weights a policy will not fly; `reason` names the rule (a /diagnostics counter)."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# why weights are refused: each counted on /diagnostics as weights_refused_<reason>
REFUSAL_REASONS = ('not_following', 'malformed', 'signature', 'untrained', 'other_run', 'older',
                   'replay', 'unfit')
# a genuine weights message holds the flying agent's networks: anything much larger is refused
# unread (its size is known before it is deserialised)
WEIGHTS_SIZE_MARGIN = 2
WEIGHTS_HEADER_ALLOWANCE = 1 << 20


def weights_message_bound(agent) -> int:
    """
    Return the most bytes a weights message for this agent may have.

    WEIGHTS_SIZE_MARGIN times its own networks as a trainer ships them, and an allowance for
    the signature and the message's framing. A crowd or an ONNX graph takes no weights (its
    refusal says why): the allowance alone.
    """
    if not hasattr(agent, 'load_state_dict') or getattr(agent, 'deploy_only', False):
        return WEIGHTS_HEADER_ALLOWANCE
    from policies.files.checkpoint import checkpoint_dict, POLICY_NETWORKS, to_bytes
    body = to_bytes(checkpoint_dict(agent, {}, POLICY_NETWORKS))
    return WEIGHTS_SIZE_MARGIN * len(body) + WEIGHTS_HEADER_ALLOWANCE
