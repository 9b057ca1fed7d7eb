# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A crowd's file: what it records of its members and judges, and how it is read back.

Written by `crowd_to_dict` and read by `crowd_from_dict` with the same refusals as a checkpoint
(sizes, bounds, finite weights, digest, and no code on load).
"""

from dataclasses import asdict
import hashlib
from typing import Dict, List, Optional, Sequence

from policies.limits import check_vehicle_fields, MAX_PARAMETERS, same_vehicle
from policies.safety.crowd import Crowd, CrowdRule, MAX_MEMBERS
import torch

CROWD_KIND = 'ua2mdc_crowd'
CROWD_FORMAT = 1


# -- building a crowd from checkpoints ---------------------------------------------------------
def source_of(checkpoint: dict, name: str) -> dict:
    """Return what a crowd records of a member or judge: name (run), digest, algorithm."""
    return {'name': str(name), 'algorithm': str(checkpoint['algorithm']),
            'digest': str(checkpoint.get('digest', '')),
            'updates': int(checkpoint.get('updates', 0) or 0)}


def check_same_vehicle(checkpoints: Sequence[dict], names: Sequence[str]) -> None:
    """Refuse (ValueError) checkpoints whose observation size or action bounds differ."""
    first = checkpoints[0]
    for checkpoint, name in zip(checkpoints, names):
        if not same_vehicle(checkpoint['obs_dim'], checkpoint['action_low'],
                            checkpoint['action_high'], first['obs_dim'], first['action_low'],
                            first['action_high']):
            raise ValueError(f'{name} flies another vehicle ({checkpoint["obs_dim"]} '
                             f'observations, bounds {checkpoint["action_low"]}..'
                             f'{checkpoint["action_high"]}) than {names[0]} '
                             f'({first["obs_dim"]}, {first["action_low"]}..'
                             f'{first["action_high"]}): a crowd flies one vehicle')


def judge_kind_of(checkpoint: dict) -> str:
    from policies.registry import algorithm_spec
    return 'cvar' if algorithm_spec(checkpoint['algorithm']).risk_aware else 'min_q'


def crowd_from_parts(members: Sequence[dict], member_layers, judges: Sequence[dict] = (),
                     rule: CrowdRule = CrowdRule(), member_names=None,
                     judge_names=None) -> Crowd:
    """
    Build a crowd from its members' deployed actors and its judges' checkpoint dicts.

    members: per member, a dict naming its vehicle (obs_dim, action_low, action_high) and its
    source (algorithm, digest, updates): a checkpoint's, or a converted actor's; member_layers:
    per member, its deployed actor's layers [(weight (out, in), bias (out,))].
    policies.files.checkpoint.crowd_from_checkpoints reads them from checkpoints.
    """
    member_names = list(member_names or [f'member {i}' for i in range(len(members))])
    judge_names = list(judge_names or [f'judge {i}' for i in range(len(judges))])
    if not members:
        raise ValueError('a crowd needs at least one member')
    check_same_vehicle(list(members) + list(judges), member_names + judge_names)
    layers = list(member_layers)
    judge_layers, kinds = None, set()
    if judges:
        critics = []
        for checkpoint, name in zip(judges, judge_names):
            kinds.add(judge_kind_of(checkpoint))
            critic = checkpoint['weights']['critic']
            count = sum(1 for key in critic if key.endswith('.weight'))
            critics.append([(critic[f'layers.{i}.weight'], critic[f'layers.{i}.bias'])
                            for i in range(count)])
        if len(kinds) > 1:
            raise ValueError('judges of one kind only: UA2-MDC critics (cvar) or TD3 critics '
                             f'(min_q), got {sorted(kinds)}')
        shapes = [[tuple(w.shape[1:]) for w, _ in c] for c in critics]
        sizes = [c[0][0].shape[0] for c in critics]
        if any(s != shapes[0] for s in shapes) or any(n != sizes[0] for n in sizes):
            raise ValueError("judges differ in their critics' sizes: a crowd stacks judges of "
                             'one architecture')
        judge_layers = [(torch.cat([c[i][0] for c in critics]),
                         torch.cat([c[i][1] for c in critics])) for i in range(len(shapes[0]))]
    first = members[0]
    sources = {'members': [source_of(c, n) for c, n in zip(members, member_names)],
               'judges': [source_of(c, n) for c, n in zip(judges, judge_names)]}
    return Crowd(layers, first['obs_dim'], first['action_low'], first['action_high'], rule,
                 judge_layers, kinds.pop() if kinds else 'cvar', len(judges), sources)


# -- the crowd file ----------------------------------------------------------------------------
def tensors_digest(tensors: Dict[str, torch.Tensor]) -> str:
    """SHA-256 over each tensor's name, shape and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name]
        if not isinstance(tensor, torch.Tensor):
            raise ValueError(f'{name} is not a tensor')
        digest.update(f'{name}{tuple(tensor.shape)}'.encode())
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    return digest.hexdigest()


def crowd_to_dict(crowd: Crowd, metadata: Optional[dict] = None) -> dict:
    """Return the crowd as plain values and tensors, for torch.save (a crowd file)."""
    tensors = {name: p.detach().clone() for name, p in crowd.named_parameters()}
    return {
        'kind': CROWD_KIND, 'crowd_format': CROWD_FORMAT, 'algorithm': Crowd.algorithm,
        'obs_dim': crowd.obs_dim, 'action_low': crowd.action_low,
        'action_high': crowd.action_high, 'num_members': crowd.num_members,
        'judge_kind': crowd.judge_kind, 'judge_groups': crowd.judge_groups,
        'rule': asdict(crowd.rule), 'sources': crowd.sources, 'tensors': tensors,
        'digest': tensors_digest(tensors), 'metadata': dict(metadata or {}),
    }


def is_crowd(obj) -> bool:
    return isinstance(obj, dict) and obj.get('kind') == CROWD_KIND


def _numbered(tensors: dict, prefix: str) -> List[torch.Tensor]:
    found = []
    while f'{prefix}.{len(found)}' in tensors:
        found.append(tensors[f'{prefix}.{len(found)}'])
    return found


def crowd_from_dict(obj) -> Crowd:
    """Rebuild a crowd from crowd_to_dict's values, every field checked first (ValueError)."""
    if not is_crowd(obj) or obj.get('crowd_format') != CROWD_FORMAT:
        raise ValueError(f'not a crowd file of format {CROWD_FORMAT}')
    missing = {'algorithm', 'obs_dim', 'action_low', 'action_high', 'num_members', 'judge_kind',
               'judge_groups', 'rule', 'tensors', 'digest'} - set(obj)
    if missing:
        raise ValueError(f'crowd file lacks {sorted(missing)}')
    obs_dim, members = obj['obs_dim'], obj['num_members']
    check_vehicle_fields(obs_dim, obj['action_low'], obj['action_high'])
    if not isinstance(members, int) or isinstance(members, bool) or \
            not 1 <= members <= MAX_MEMBERS:
        raise ValueError(f'a crowd has 1-{MAX_MEMBERS} members, got {members!r}'[:200])
    tensors = obj['tensors']
    if not isinstance(tensors, dict) or not all(isinstance(t, torch.Tensor)
                                                for t in tensors.values()):
        raise ValueError('crowd tensors must map names to tensors')
    if tensors_digest(tensors) != obj['digest']:
        raise ValueError('crowd digest mismatch: the file is corrupted')
    if sum(t.numel() for t in tensors.values()) > MAX_PARAMETERS:
        raise ValueError(f'crowd has more than {MAX_PARAMETERS:,} parameters')
    for name, tensor in tensors.items():
        if tensor.dtype != torch.float32 or not torch.all(torch.isfinite(tensor)):
            raise ValueError(f'{name}: float32, finite values expected')
    rule = obj['rule']
    fields = set(CrowdRule.__dataclass_fields__)
    if not isinstance(rule, dict) or not set(rule) <= fields:
        raise ValueError(f'crowd rule must be a mapping of {sorted(fields)}')
    weights = _numbered(tensors, 'actor_weights')
    biases = _numbered(tensors, 'actor_biases')
    if not weights or len(weights) != len(biases) or \
            any(w.dim() != 3 or w.shape[0] != members for w in weights) or \
            any(b.shape != (members, 1, w.shape[2]) for w, b in zip(weights, biases)):
        raise ValueError('crowd actor tensors are malformed')
    for a, b in zip(weights[:-1], weights[1:]):
        if a.shape[2] != b.shape[1]:
            raise ValueError('crowd actor layers do not chain')
    member_layers = [[(w[i].t(), b[i, 0]) for w, b in zip(weights, biases)]
                     for i in range(members)]
    judge_w = _numbered(tensors, 'judge_weights')
    judge_b = _numbered(tensors, 'judge_biases')
    if len(judge_w) != len(judge_b) or \
            any(w.dim() != 3 or b.shape != (w.shape[0], 1, w.shape[2])
                for w, b in zip(judge_w, judge_b)) or \
            any(a.shape[2] != b.shape[1] or a.shape[0] != b.shape[0]
                for a, b in zip(judge_w[:-1], judge_w[1:])):
        raise ValueError('crowd judge tensors are malformed')
    groups = obj['judge_groups']
    if not isinstance(groups, int) or isinstance(groups, bool) or groups < 0:
        raise ValueError('judge_groups must be an integer >= 0')
    sources = obj.get('sources', {})
    if not isinstance(sources, dict):
        raise ValueError('crowd sources must be a mapping')
    try:
        crowd_rule = CrowdRule(**rule)
    except TypeError as error:
        raise ValueError(f'crowd rule: {error}') from None
    return Crowd(member_layers, obs_dim, obj['action_low'], obj['action_high'], crowd_rule,
                 list(zip(judge_w, judge_b)) or None, obj['judge_kind'], groups, sources)
