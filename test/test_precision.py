# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
bf16 training (`train --precision`): which CPUs get it, and that it learns what fp32 learns.

These hold on any CPU: where bf16 is emulated the updates are slower, not different.
"""

import csv

import numpy as np
from policies.config import TD3Config, UA2MDCConfig
from policies.cpu import cpu_flags, NATIVE_BF16_FLAGS, resolve_precision
from policies.files.checkpoint import checkpoint_dict, make_agent
from policies.transition import Transition
import pytest
import torch
from ua2mdc_ros.tools import train

CONFIGS = {'ua2mdc': UA2MDCConfig(hidden_sizes=(64, 64), num_quantiles=8, buffer_size=2000,
                                  batch_size=64, learning_starts=64),
           'td3': TD3Config(hidden_sizes=(64, 64), buffer_size=2000, batch_size=64,
                            learning_starts=64, policy_delay=1)}


def filled_agent(algorithm: str, seed: int = 0):
    agent = make_agent(algorithm, 8, [-1.0, -1.0], [1.0, 1.0], CONFIGS[algorithm], seed)
    rng = np.random.default_rng(seed)
    for _ in range(500):
        obs = rng.normal(size=8)
        agent.store(Transition(obs, rng.uniform(-1, 1, 2), rng.normal(), rng.normal(size=8),
                               bool(rng.random() < 0.05), False))
    return agent


def test_auto_picks_bf16_only_where_the_cpu_has_it_natively():
    assert resolve_precision('auto', {'avx2', 'avx512f', 'avx512bw'})[0] == 'fp32'
    assert resolve_precision('auto', {'avx512f', 'avx512_bf16'})[0] == 'bf16'
    assert resolve_precision('auto', {'amx_tile', 'amx_bf16'})[0] == 'bf16'
    assert resolve_precision('auto', set()) == (
        'fp32', 'auto: this CPU has no native bf16 (no avx512_bf16 or amx_bf16)')
    assert resolve_precision('fp32', {'avx512_bf16'})[0] == 'fp32'
    precision, why = resolve_precision('bf16', {'avx2'})
    assert precision == 'bf16' and 'slower than fp32' in why
    with pytest.raises(ValueError, match='precision must be one of'):
        resolve_precision('fp16')


def test_auto_reads_this_machines_cpu():
    flags = cpu_flags()
    native = bool(flags & set(NATIVE_BF16_FLAGS))
    assert resolve_precision('auto')[0] == ('bf16' if native else 'fp32')


def loss_and_gradients(agent, batch, precision: str):
    """Return the critic and actor losses and their gradients on one batch, in `precision`."""
    agent.set_precision(precision)
    out = {}
    for name, parameters, loss_of in (
            ('critic', agent.critic_parameters, lambda: agent.critic_loss(batch)[0]),
            ('actor', agent.actor_parameters, lambda: agent.actor_loss(batch))):
        with agent.update_precision():
            loss = loss_of()
        assert loss.dtype == torch.float32      # the loss itself is float32 either way
        gradients = torch.autograd.grad(loss, parameters)
        out[name] = (loss.item(), torch.cat([g.flatten() for g in gradients]))
    return out


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3'])
def test_bf16_losses_and_gradients_agree_with_fp32_within_bf16_precision(algorithm):
    """
    The same batch and weights: bf16 matmuls move a loss by about bf16's resolution.

    bf16 keeps 8 bits of mantissa (a relative step of 2^-8, 0.4 %); through two hidden layers
    the losses agree within 3 % and the gradients point the same way (cosine > 0.99). They
    must differ at all: otherwise bf16 was not used and this test would prove nothing.
    """
    agent = filled_agent(algorithm)
    torch.manual_seed(0)
    batch = agent.buffer.sample(64)
    state = torch.get_rng_state()
    fp32 = loss_and_gradients(agent, batch, 'fp32')
    torch.set_rng_state(state)           # the same parameter noise draw for UA2-MDC's actor
    bf16 = loss_and_gradients(agent, batch, 'bf16')
    for name in ('critic', 'actor'):
        (loss32, grad32), (loss16, grad16) = fp32[name], bf16[name]
        assert loss16 != loss32, f'{name}: bf16 changed nothing'
        assert abs(loss16 - loss32) <= 0.03 * abs(loss32) + 1e-4, (name, loss32, loss16)
        cosine = torch.nn.functional.cosine_similarity(grad32, grad16, dim=0).item()
        assert cosine > 0.99, (name, cosine)
        assert abs(grad16.norm().item() / grad32.norm().item() - 1) < 0.05, name


def test_under_bf16_the_matmuls_run_in_bf16_and_the_weights_stay_float32():
    agent = filled_agent('ua2mdc')
    agent.set_precision('bf16')
    obs = torch.zeros(4, 8)
    with agent.update_precision():
        assert agent.critic(obs, torch.zeros(4, 2)).dtype == torch.bfloat16
    for _ in range(100):
        agent.train_step()
    for name, network in agent.networks().items():
        for tensor in network.state_dict().values():
            assert tensor.dtype == torch.float32 and torch.isfinite(tensor).all(), name
    for optimizer in agent.optimizers().values():
        for moments in optimizer.state.values():
            for value in moments.values():
                if torch.is_tensor(value) and value.is_floating_point():
                    assert value.dtype == torch.float32 and torch.isfinite(value).all()
    saved = checkpoint_dict(agent, {})
    assert all(t.dtype == torch.float32 for net in saved['weights'].values()
               for t in net.values())
    # decisions are float32 whatever the agent trains in
    command, diagnostics = agent.act(np.zeros(8), explore=False)
    assert command.dtype == np.float32 and np.isfinite(diagnostics.cvar_mean)


def test_set_precision_refuses_what_it_cannot_train_in():
    with pytest.raises(ValueError, match="'fp32' or 'bf16'"):
        filled_agent('td3').set_precision('auto')


SMALL = ['--algorithm', 'td3', '--buffer-size', '5000', '--hidden-sizes', '32', '32',
         '--batch-size', '32', '--learning-starts', '64', '--validate-every', '0',
         '--checkpoint-every', '2']


def test_a_bf16_run_resumes_exactly_in_bf16_and_refuses_another_precision(tmp_path, capsys):
    train.main([*SMALL, '--precision', 'bf16', '--episodes', '3',
                '--output-dir', str(tmp_path / 'whole')])
    train.main([*SMALL, '--precision', 'bf16', '--episodes', '2',
                '--output-dir', str(tmp_path / 'split')])
    with pytest.raises(SystemExit, match='trains in bf16; resume it with --precision bf16'):
        train.main([*SMALL, '--precision', 'fp32', '--episodes', '3', '--resume',
                    '--output-dir', str(tmp_path / 'split')])
    capsys.readouterr()
    train.main([*SMALL, '--precision', 'auto', '--episodes', '3', '--resume',
                '--output-dir', str(tmp_path / 'split')])
    assert "precision bf16 (the resumed run's own)" in capsys.readouterr().err

    def rows(name):
        return [(r['return'], r['steps'], r['critic_loss'])
                for r in csv.DictReader((tmp_path / name / 'episodes.csv').open())]
    assert rows('whole') == rows('split')
    # and bf16 is not fp32: the same run in fp32 learns other numbers
    train.main([*SMALL, '--precision', 'fp32', '--episodes', '3',
                '--output-dir', str(tmp_path / 'fp32')])
    assert rows('fp32') != rows('whole')
