# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Checkpoints: weights plus the metadata needed to rebuild the agent, never arbitrary pickle.

A checkpoint is a dict of tensors and plain Python values, written with torch.save and read
with torch.load(weights_only=True). Files are written atomically: temporary file in the same
folder, fsync, rename, fsync of the folder; a crash leaves the old file or the new one.
The same bytes travel over ROS when the trainer ships weights to a policy node.
"""

import dataclasses
import hashlib
import io
import math
import os
from pathlib import Path
import tempfile
from typing import Optional, Sequence, Union
import warnings

from policies.agent import OffPolicyAgent
from policies.config import AgentConfig, config_to_dict
from policies.files.crowd_file import crowd_from_dict, crowd_from_parts, is_crowd
from policies.limits import check_vehicle_fields, MAX_PARAMETERS
from policies.registry import algorithm_spec, config_from_dict, REGISTRY
from policies.safety.alarm import calibration_from_metadata
from policies.safety.crowd import Crowd, CrowdRule
import torch

FORMAT_VERSION = 1


def make_agent(algorithm: str, obs_dim: int, action_low, action_high,
               config: Optional[AgentConfig] = None, seed: int = 0) -> OffPolicyAgent:
    """Build a registered algorithm's agent for a vehicle of obs_dim observations and bounds."""
    spec = algorithm_spec(algorithm)
    config = spec.default_config() if config is None else config
    if not isinstance(config, spec.config_class):
        raise ValueError(f'a {algorithm} agent needs a {spec.config_class.__name__}, got a '
                         f'{type(config).__name__}')
    agent = spec.agent_class()(config, obs_dim, action_low, action_high, seed)
    agent.algorithm = spec.name     # the registry names it (td3 and ddpg share one class)
    return agent


def weights_digest(weights: dict) -> str:
    """
    SHA-256 over every tensor's name, shape and bytes, in name order.

    A checkpoint carries it and loading recomputes it, so corrupted tensor bytes are refused (a zip
    can stay intact).
    """
    digest = hashlib.sha256()
    for network in sorted(weights):
        for name in sorted(weights[network]):
            tensor = weights[network][name]
            if not isinstance(tensor, torch.Tensor):
                raise ValueError(f'{network}.{name} is not a tensor')
            digest.update(f'{network}.{name}{tuple(tensor.shape)}'.encode())
            digest.update(tensor.detach().contiguous().numpy().tobytes())
    return digest.hexdigest()


# what deciding needs: a policy checkpoint holds these, and its target networks start as copies
POLICY_NETWORKS = ('actor', 'critic')


def checkpoint_dict(agent: OffPolicyAgent, metadata: Optional[dict] = None,
                    networks: Optional[Sequence[str]] = None) -> dict:
    """Return the checkpoint of an agent: every network's weights, or those named."""
    weights = {name: w for name, w in agent.state_dict().items()
               if networks is None or name in networks}
    return {
        'format_version': FORMAT_VERSION,
        'algorithm': agent.algorithm,
        'config': config_to_dict(agent.config),
        'obs_dim': agent.obs_dim,
        'action_low': agent.action_low,
        'action_high': agent.action_high,
        'parameter_count': agent.parameter_count(),
        'weights': weights,
        'digest': weights_digest(weights),
        'updates': agent.num_updates,   # how trained: a policy never adopts older weights
        'metadata': dict(metadata or {}),
    }


def check_finite(weights: dict) -> None:
    """Nothing non-finite is ever saved: raise ValueError naming the first bad tensor."""
    for network, tensors in weights.items():
        for name, tensor in tensors.items():
            if not torch.all(torch.isfinite(tensor)):
                raise ValueError(f'refusing to save non-finite weights ({network}.{name})')


def to_bytes(obj: dict) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def unreadable_reason(error: Exception) -> str:
    """
    Say in one line why torch could not read a file as tensors and plain values.

    torch's own text suggests loading with weights_only=False, which would run any code the
    file holds: never the advice here.
    """
    text = str(error)
    if 'Weights only load failed' in text:
        return ('it holds something other than tensors and plain values (perhaps code, '
                'which is never run) or is not a torch file')
    if 'zip archive' in text or 'central directory' in text:
        return 'a truncated or corrupted torch file'
    return f'not a readable torch file ({(text.splitlines() or [type(error).__name__])[0][:120]})'


def reason_of(error: Exception) -> str:
    """Our own refusals (ValueError) as they are; whatever torch raised, in one line."""
    return str(error) if type(error) is ValueError else unreadable_reason(error)


def from_bytes(data: bytes) -> dict:
    """
    Parse checkpoint (or crowd file) bytes safely: weights_only, tensors and plain values only.

    A crowd file (policies.safety.crowd) is checked as a crowd and returned as its dict.
    """
    if not data:
        raise ValueError('not a readable checkpoint: the file is empty')
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')   # torch's notes on pickle protocols
            obj = torch.load(io.BytesIO(data), weights_only=True, map_location='cpu')
    except Exception as error:  # torch raises several types for corrupt data
        raise ValueError(f'not a readable checkpoint: {unreadable_reason(error)}') from None
    if is_crowd(obj):
        crowd_from_dict(obj)   # every field checked
        return obj
    return validate_checkpoint(obj)


def validate_checkpoint(obj) -> dict:
    """Every field's type and range, checked before anything is built from it (ValueError)."""
    if not isinstance(obj, dict) or 'format_version' not in obj:
        raise ValueError('not a ua2mdc checkpoint (no format_version)')
    if obj['format_version'] != FORMAT_VERSION:
        raise ValueError(f"checkpoint format {obj['format_version']!r}, this code reads "
                         f'{FORMAT_VERSION}')
    missing = {'algorithm', 'config', 'obs_dim', 'action_low', 'action_high',
               'weights'} - set(obj)
    if missing:
        raise ValueError(f'checkpoint lacks {sorted(missing)}')
    if not isinstance(obj['algorithm'], str) or obj['algorithm'] not in REGISTRY:
        raise ValueError(f"unknown algorithm {obj['algorithm']!r}"[:200])
    check_vehicle_fields(obj['obs_dim'], obj['action_low'], obj['action_high'])
    metadata = obj.get('metadata', {})
    if not isinstance(metadata, dict):
        raise ValueError(f'metadata must be a mapping, got {type(metadata).__name__}')
    threshold = metadata.get('shield_threshold', 0.0)   # policies.safety.shield.THRESHOLD_KEY
    if not isinstance(threshold, (int, float)) or isinstance(threshold, bool) or \
            not math.isfinite(threshold) or threshold < 0:
        raise ValueError(f'shield_threshold must be a finite number >= 0, got {threshold!r}'
                         [:200])
    calibration_from_metadata(metadata)   # a stored crash alarm must be a sound one
    updates = obj.get('updates', 0)
    if not isinstance(updates, int) or isinstance(updates, bool) or not 0 <= updates < 2**63:
        raise ValueError(f'updates must be an integer in [0, 2^63), got {updates!r}'[:200])
    for key in ('weights_version', 'trainer_run'):
        value = metadata.get(key, 0)
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < 2**63:
            raise ValueError(f'{key} must be an integer in [0, 2^63), got {value!r}'[:200])
    if not isinstance(obj['weights'], dict) or not all(
            isinstance(w, dict) for w in obj['weights'].values()):
        raise ValueError('weights must map network names to tensor dicts')
    if 'digest' in obj and weights_digest(obj['weights']) != obj['digest']:
        raise ValueError('weights digest mismatch: the checkpoint is corrupted')
    config = config_from_dict(obj['algorithm'], obj['config'])  # types and ranges
    count = estimated_parameters(obj['algorithm'], config, obj['obs_dim'], len(obj['action_low']))
    if count > MAX_PARAMETERS:
        raise ValueError(f'checkpoint asks for {count:,} parameters, beyond {MAX_PARAMETERS:,}')
    return obj


def estimated_parameters(algorithm: str, config, obs_dim: int, action_dim: int) -> int:
    """Return the parameters a checkpoint's networks will have, from sizes alone (no tensors)."""
    agent_class = algorithm_spec(algorithm).agent_class()
    return agent_class.estimated_parameters(config, obs_dim, action_dim)


def agent_from_checkpoint(obj: dict, seed: int = 0,
                          buffer_size: Optional[int] = None) -> OffPolicyAgent:
    """
    Return the saved agent with its weights (a crowd file's dict: the crowd).

    buffer_size overrides the saved replay capacity (a policy that only decides needs 1).
    """
    if is_crowd(obj):
        return crowd_from_dict(obj)   # decides only: no buffer, no training state
    obj = validate_checkpoint(obj)
    config = config_from_dict(obj['algorithm'], obj['config'])
    if buffer_size is not None:
        config = dataclasses.replace(config, buffer_size=buffer_size)
    agent = make_agent(obj['algorithm'], obj['obs_dim'], obj['action_low'], obj['action_high'],
                       config, seed)
    # a policy checkpoint (POLICY_NETWORKS) has no targets: they start as copies, as when an
    # agent is built, so training from it (initial_checkpoint) begins where a fresh agent does
    agent.load_state_dict(obj['weights'], networks=sorted(obj['weights']))
    everything = agent.networks()
    for name, network in everything.items():
        online = name[:-len('_target')]
        if name.endswith('_target') and name not in obj['weights'] and online in everything:
            network.load_state_dict(everything[online].state_dict())
    agent.num_updates = checkpoint_updates(obj)
    return agent


def checkpoint_updates(saved: dict) -> int:
    """Return the updates behind a checkpoint's weights (older files: their metadata's count)."""
    metadata = saved.get('metadata', {})
    for value in (saved.get('updates'), metadata.get('updates'), metadata.get('total_steps')):
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**63:
            return value
    return 0


TEMP_SUFFIX = '.tmp'   # atomic_write_bytes' temporary files: .<name>.<random>.tmp


def remove_stale_temp_files(folder: Union[str, Path]) -> int:
    """Remove what an interrupted atomic write left in folder (kill -9); -> how many."""
    removed = 0
    for stale in Path(folder).glob(f'.*{TEMP_SUFFIX}'):
        stale.unlink(missing_ok=True)
        removed += 1
    return removed


def atomic_write_bytes(path: Union[str, Path], data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix=TEMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a checkpoint is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def save_checkpoint(path: Union[str, Path], agent: OffPolicyAgent,
                    metadata: Optional[dict] = None,
                    networks: Optional[Sequence[str]] = None) -> None:
    """
    Write atomically: every network, or those named (POLICY_NETWORKS: half the size).

    Refuses (ValueError) weights that are not finite, so the last good file stays.
    """
    saved = checkpoint_dict(agent, metadata, networks)
    check_finite(saved['weights'])
    atomic_write_bytes(path, to_bytes(saved))


def read_checkpoint(path: Union[str, Path]) -> dict:
    return from_bytes(Path(path).read_bytes())


def load_agent(path: Union[str, Path], seed: int = 0,
               buffer_size: Optional[int] = None) -> OffPolicyAgent:
    """Rebuild an agent from a checkpoint file (buffer_size: as agent_from_checkpoint)."""
    return agent_from_checkpoint(read_checkpoint(path), seed, buffer_size)


def save_resume_state(path: Union[str, Path], agent: OffPolicyAgent,
                      extra: Optional[dict] = None, metadata: Optional[dict] = None) -> None:
    """
    Everything a run needs to continue exactly.

    Weights, optimisers, replay memory, the agent's generators and torch's RNG, plus the caller's
    own entries (`extra`).
    """
    state = {
        'checkpoint': checkpoint_dict(agent, metadata),
        'training': agent.training_state_dict(),
        'torch_rng': torch.get_rng_state(),
        **(extra or {}),
    }
    check_finite(state['checkpoint']['weights'])
    path = Path(path)
    # the previous state stays beside it, for load_resume_state, but only a good one: a
    # corrupt resume.pt (the reason a run fell back to resume.prev.pt) is overwritten, never
    # rotated over the good fallback
    if path.exists() and resume_state_verifies(path):
        os.replace(path, previous_path(path))
    write_resume_state(path, state)


def resume_state_verifies(path: Union[str, Path]) -> bool:
    """Whether a resume state file reads back with its digest intact."""
    try:
        read_resume_state(path, unpickle=False)
    except Exception:  # noqa: B902 -- torch raises several types for unreadable files
        return False
    return True


def write_resume_state(path: Union[str, Path], state: dict) -> None:
    """Write a resume state dict atomically, as read_resume_state reads it back."""
    payload = to_bytes(state)
    # the file holds the state's bytes and their digest, checked before they are read
    wrapped = to_bytes({'resume_format': 1, 'sha256': hashlib.sha256(payload).hexdigest(),
                        'state': torch.frombuffer(bytearray(payload), dtype=torch.uint8)})
    atomic_write_bytes(path, wrapped)


def previous_path(path: Union[str, Path]) -> Path:
    """Where save_resume_state keeps the state it replaces: resume.pt -> resume.prev.pt."""
    path = Path(path)
    return path.with_name(f'{path.stem}.prev{path.suffix}')


def read_resume_state(path: Union[str, Path], unpickle: bool = True) -> dict:
    """
    Return the state dict saved by save_resume_state, its digest checked (ValueError).

    unpickle=False checks the digest only (and returns {}).
    """
    try:
        outer = torch.load(path, weights_only=True)
    except Exception as error:  # torch raises several types for unreadable files
        raise ValueError(unreadable_reason(error)) from None
    if isinstance(outer, dict) and outer.get('resume_format') == 1:
        payload = outer['state'].numpy().tobytes()
        if hashlib.sha256(payload).hexdigest() != outer['sha256']:
            raise ValueError('digest mismatch: the file is corrupted')
        return torch.load(io.BytesIO(payload), weights_only=True) if unpickle else {}
    if not isinstance(outer, dict) or 'checkpoint' not in outer:
        raise ValueError('not a resume state')
    return outer  # written before the digest (same state, unwrapped)


def load_resume_state(path: Union[str, Path], seed: int = 0, fallback: bool = True,
                      warn=None):
    """
    -> (agent restored exactly, the whole state dict for the caller's own entries).

    Restores torch's RNG as a side effect, as the run had it. A resume state that cannot be read or
    does not verify is refused with its file named; with fallback, the previous one
    (resume.prev.pt) is tried, and warn(message) says so.
    """
    path = Path(path)
    try:
        state = read_resume_state(path)
        agent = agent_from_checkpoint(state['checkpoint'], seed)
    except Exception as error:  # torch raises several types for unreadable files
        empty = path.is_file() and path.stat().st_size == 0
        problem = (f'{path} is not a usable resume state: '
                   f"{'the file is empty' if empty else reason_of(error)}")
        previous = previous_path(path)
        if not (fallback and previous.exists()):
            raise ValueError(problem) from error
        if warn is not None:
            warn(f'{problem}; falling back to {previous}')
        return load_resume_state(previous, seed, fallback=False)
    agent.load_training_state_dict(state['training'])
    torch.set_rng_state(state['torch_rng'])
    return agent, state


def crowd_from_checkpoints(members: Sequence[dict], judges: Sequence[dict] = (),
                           rule: CrowdRule = CrowdRule(), member_names=None, judge_names=None,
                           member_layers=None) -> Crowd:
    """
    Build a crowd (policies/safety/crowd.py) from checkpoint dicts (read_checkpoint's).

    Each member flies its deployed actor (agent.deployed_actor_layers); member_layers gives,
    per member, layers to fly instead (None: its checkpoint's), for an actor converted from
    another library whose dict then only names its vehicle (ua2mdc_ros.tools.make_crowd).
    """
    names = list(member_names or [f'member {i}' for i in range(len(members))])
    given = list(member_layers or [None] * len(members))
    layers = []
    for checkpoint, name, own in zip(members, names, given):
        if own is not None:
            layers.append(own)
            continue
        try:
            layers.append(agent_from_checkpoint(checkpoint, buffer_size=1)
                          .deployed_actor_layers())
        except ValueError as error:
            raise ValueError(f'{name}: {error}') from None
    return crowd_from_parts(members, layers, judges, rule, names, judge_names)
