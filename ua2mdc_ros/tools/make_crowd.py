# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
r"""
`make_crowd`: bundle trained policies into one crowd file that flies as one decision.

    make_crowd crowd.pt --member runs/a/best.pt --member runs/b/best.pt --member peer/best.zip \\
        --judge runs/a/best.pt --judge runs/b/best.pt --rule gated --gate 0.12 --margin 5

Members: checkpoints of any algorithm whose deployed actor is an MLP (UA2-MDC, TD3, DDPG), or a
Stable-Baselines3 TD3 model (.zip: its actor's weights are read as tensors; nothing in the zip
is unpickled). Judges: UA2-MDC checkpoints (their quantile critics, rule scores by CVaR) or TD3
checkpoints (their twin critics, by min Q), never both. Every file is read with the checkpoint
refusals (sizes, non-finite weights, digest, no code on load), and a member or judge that flies
another vehicle (observation size or action bounds) is refused. The crowd file records where
each came from (its path, digest and algorithm); policy_node, evaluate and export take it as
they take a checkpoint. The rule: policies/safety/crowd.py.
"""

import argparse
import hashlib
import io
import json
from pathlib import Path
import sys
import zipfile

from policies.files.checkpoint import (atomic_write_bytes, crowd_from_checkpoints, read_checkpoint,
                                       to_bytes)
from policies.files.crowd_file import crowd_to_dict
from policies.safety.crowd import Crowd, CrowdRule, RULES
import torch
from ua2mdc_ros.tools.cli import one_line_errors

SB3_ACTOR_PREFIX = 'actor.mu.'   # Stable-Baselines3 TD3: actor.mu = Linear, ReLU, ..., Tanh
MAX_SB3_ZIP_ENTRY = 200 * 2**20


def sb3_bounds(data: dict, key: str):
    """Return an SB3 Box's low or high from its printed NumPy array ('[-1. -1.]'), unpickled."""
    text = str(data.get('action_space', {}).get(key, ''))
    try:
        values = [float(v) for v in text.strip().strip('[]').split()]
    except ValueError:
        values = []
    if not values:
        raise ValueError(f'cannot read the action bounds ({text!r:.60})')
    return values


def read_sb3_actor(path: Path):
    """
    Read a Stable-Baselines3 TD3 model's deployed actor as crowd member layers.

    -> (a checkpoint-like dict naming its vehicle and digest, [(weight, bias)]). ValueError for
    anything that is not such a model.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            if any(archive.getinfo(n).file_size > MAX_SB3_ZIP_ENTRY for n in ('policy.pth',
                                                                              'data')):
                raise ValueError('entries too large for an SB3 model')
            policy_bytes = archive.read('policy.pth')
            data = json.loads(archive.read('data'))
    except (KeyError, zipfile.BadZipFile, json.JSONDecodeError) as error:
        raise ValueError(f'{path}: not a Stable-Baselines3 model ({error})') from None
    try:
        weights = torch.load(io.BytesIO(policy_bytes), weights_only=True, map_location='cpu')
    except Exception as error:  # noqa: B902 -- torch raises several types for corrupt data
        raise ValueError(f'{path}: unreadable policy weights ({error})') from None
    indices = sorted({int(k[len(SB3_ACTOR_PREFIX):].split('.')[0]) for k in weights
                      if k.startswith(SB3_ACTOR_PREFIX)})
    if not indices:
        raise ValueError(f'{path}: no TD3 actor (actor.mu.*) in its policy')
    layers = []
    for index in indices:
        weight = weights.get(f'{SB3_ACTOR_PREFIX}{index}.weight')
        bias = weights.get(f'{SB3_ACTOR_PREFIX}{index}.bias')
        if not isinstance(weight, torch.Tensor) or not isinstance(bias, torch.Tensor) or \
                weight.dim() != 2 or bias.shape != (weight.shape[0],):
            raise ValueError(f'{path}: actor layer {index} is malformed')
        if not (torch.all(torch.isfinite(weight)) and torch.all(torch.isfinite(bias))):
            raise ValueError(f'{path}: actor layer {index} has non-finite weights')
        layers.append((weight.float(), bias.float()))
    low, high = sb3_bounds(data, 'low'), sb3_bounds(data, 'high')
    action_dim = layers[-1][0].shape[0]
    low, high = (low * action_dim if len(low) == 1 else low), \
        (high * action_dim if len(high) == 1 else high)
    vehicle = {'algorithm': 'sb3_td3', 'obs_dim': int(layers[0][0].shape[1]),
               'action_low': low, 'action_high': high,
               'digest': hashlib.sha256(policy_bytes).hexdigest(),
               'updates': int(data.get('_n_updates', 0) or 0)}
    return vehicle, layers


def read_member(path: Path):
    """-> (checkpoint dict, layers or None): a checkpoint, or an SB3 model's converted actor."""
    if path.suffix == '.zip':
        return read_sb3_actor(path)
    return read_checkpoint(path), None


def build_crowd(members, judges=(), rule: CrowdRule = CrowdRule()) -> Crowd:
    """Return a crowd of member files and judge files (paths), named by their paths."""
    read = [read_member(Path(p)) for p in members]
    return crowd_from_checkpoints(
        [c for c, _ in read], [read_checkpoint(Path(p)) for p in judges], rule,
        [str(p) for p in members], [str(p) for p in judges], [layers for _, layers in read])


def save_crowd(crowd: Crowd, path, metadata=None) -> None:
    atomic_write_bytes(path, to_bytes(crowd_to_dict(crowd, metadata)))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='make_crowd', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('output', type=Path, help='the crowd file to write (.pt)')
    parser.add_argument('--member', type=Path, action='append', required=True,
                        help='a member: checkpoint (.pt) or Stable-Baselines3 TD3 model (.zip)')
    parser.add_argument('--judge', type=Path, action='append', default=[],
                        help='a judge: a UA2-MDC or TD3 checkpoint whose critics score')
    parser.add_argument('--rule', choices=RULES, default='mean')
    parser.add_argument('--gate', type=float, default=0.0,
                        help="gated: the judges decide only while the members' spread exceeds "
                             'this')
    parser.add_argument('--margin', type=float, default=0.0,
                        help='gated: a member displaces the mean only by scoring this higher')
    parser.add_argument('--alpha', type=float, default=CrowdRule.alpha,
                        help="UA2-MDC judges' CVaR level")
    parser.add_argument('--lambda', dest='ucb_lambda', type=float, default=0.0,
                        help="UA2-MDC judges' lambda")
    return parser


@one_line_errors('make_crowd')
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    rule = CrowdRule(args.rule, args.alpha, args.ucb_lambda, args.gate, args.margin)
    crowd = build_crowd(args.member, args.judge, rule)
    save_crowd(crowd, args.output)
    print(f'make_crowd: wrote {args.output}: {crowd.num_members} members, '
          f'{len(args.judge)} judges ({crowd.num_critics} critics, {crowd.judge_kind}), rule '
          f'{rule.name}, {crowd.parameter_count():,} parameters')
    return 0


if __name__ == '__main__':
    sys.exit(main())
