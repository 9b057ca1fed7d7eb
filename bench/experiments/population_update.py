# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A population's update batched over its agents (torch.func.vmap) against one agent after another.

    python bench/experiments/population_update.py [--agents 5] [--output records/NN.json]

The batched way is the design a population could take: the P agents' parameters stacked along
a leading dimension, the agent's own critic_loss and actor_loss run once for all through
torch.func.vmap (so the critics' matmuls become one (P x M)-member batched matmul), one fused
Adam over the stacked parameters (Adam is elementwise: the same maths per agent) and the soft
target updates as one lerp. It is checked to take the same update as the P agents' own
updates given the same batches and parameter noise (the noise fixed for the check), then
timed against P agent.train_step() calls one after another, in alternating rounds, with 1 and
2 threads. It leaves out what a real one would need (a per-agent skip of non-finite updates,
each agent's act() on views of the stacked weights, per-seed checkpoints): `train --seeds`
runs its agents one after another, because this is what the batching buys.
"""

import argparse
import copy
import json
from pathlib import Path
import statistics
import sys

HERE = Path(__file__).resolve().parent
# the package (the repository root) and bench/ (core, machine)
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

import core  # noqa: E402
from machine import machine  # noqa: E402
from policies.buffer import ReplaySamples  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from policies.networks import NoisyLinear  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402
from torch.func import functional_call, stack_module_state, vmap  # noqa: E402


def filled_agents(count: int) -> list:
    return [core.filled_agent('ua2mdc', seed=seed) for seed in range(count)]


class Networks(nn.Module):
    """An agent's four networks as one module, so functional_call can swap their parameters."""

    def __init__(self, agent):
        super().__init__()
        self.agent = agent
        self.actor, self.actor_target = agent.actor, agent.actor_target
        self.critic, self.critic_target = agent.critic, agent.critic_target

    def forward(self, loss: str, batch: ReplaySamples) -> torch.Tensor:
        if loss == 'critic':
            return self.agent.critic_loss(batch)[0]
        return self.agent.actor_loss(batch)


class BatchedUpdate:
    """UA2MDC.update for P agents at once, on stacked copies of their parameters."""

    def __init__(self, agents):
        self.agents = agents
        modules = [Networks(agent) for agent in agents]
        self.params, _ = stack_module_state(modules)
        self.template = modules[0]
        self.keys = {net: [k for k in self.params if k.startswith(f'{net}.')]
                     for net in ('actor', 'critic')}
        for key in self.params:   # target networks are not trained
            self.params[key].requires_grad_(not key.split('.')[0].endswith('_target'))
        config = agents[0].config
        self.optimizers = {
            net: torch.optim.Adam([self.params[k] for k in keys], fused=True,
                                  lr=config.actor_lr if net == 'actor' else config.critic_lr)
            for net, keys in self.keys.items()}
        self.loss = vmap(lambda params, batch, loss: functional_call(
            self.template, params, (loss, batch)), in_dims=(0, 0, None), randomness='different')

    def stacked_batch(self) -> ReplaySamples:
        batches = [agent.buffer.sample(agent.config.batch_size) for agent in self.agents]
        return ReplaySamples(*(torch.stack(field) for field in zip(*batches)))

    def step(self, net: str, loss: torch.Tensor) -> None:
        parameters = [self.params[k] for k in self.keys[net]]
        self.optimizers[net].zero_grad(set_to_none=True)
        loss.sum().backward(inputs=parameters)   # each agent's slice: its own loss's gradient
        self.optimizers[net].step()
        with torch.no_grad():
            targets = [self.params[k.replace(f'{net}.', f'{net}_target.', 1)]
                       for k in self.keys[net]]
            torch._foreach_lerp_(targets, parameters, self.agents[0].config.tau)

    def update(self, batch: ReplaySamples = None) -> None:
        batch = self.stacked_batch() if batch is None else batch
        self.step('critic', self.loss(self.params, batch, 'critic'))
        self.step('actor', self.loss(self.params, batch, 'actor'))


def largest_difference(agents, batched: BatchedUpdate) -> float:
    """Largest |difference| between each agent's parameters and its slice of the batched ones."""
    worst = 0.0
    with torch.no_grad():
        for index, agent in enumerate(agents):
            own = dict(Networks(agent).named_parameters())
            for key, stacked in batched.params.items():
                worst = max(worst, float((stacked[index] - own[key]).abs().max()))
    return worst


def check_same_update(count: int) -> float:
    """One update each way from the same agents, batches and (fixed) parameter noise."""
    agents = filled_agents(count)
    singles = copy.deepcopy(agents)
    batched = BatchedUpdate(agents)
    batches = [agent.buffer.sample(agent.config.batch_size) for agent in agents]
    original = NoisyLinear.scaled_noise
    NoisyLinear.scaled_noise = staticmethod(lambda shape: torch.full(tuple(shape), 0.7))
    try:
        for agent, batch in zip(singles, batches):
            agent.update(batch)
        batched.update(ReplaySamples(*(torch.stack(field) for field in zip(*batches))))
    finally:
        NoisyLinear.scaled_noise = original
    return largest_difference(singles, batched)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--agents', type=int, default=5)
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--reps', type=int, default=30)
    parser.add_argument('--output', type=Path)
    args = parser.parse_args()
    configure_cpu(1)
    difference = check_same_update(args.agents)
    agents = filled_agents(args.agents)
    batched = BatchedUpdate(copy.deepcopy(agents))

    def one_after_another():
        for agent in agents:
            agent.train_step()
    rows = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        times = {'one_after_another': [], 'batched': []}
        for r in range(args.rounds):
            order = [('one_after_another', one_after_another), ('batched', batched.update)]
            for name, fn in (order if r % 2 == 0 else order[::-1]):
                times[name].append(core.median_seconds(fn, args.reps) * 1e3)
        medians = {name: statistics.median(t) for name, t in times.items()}
        rows[threads] = {'one_after_another_ms': medians['one_after_another'],
                         'batched_ms': medians['batched'],
                         'speedup': medians['one_after_another'] / medians['batched'],
                         'rounds': times}
        print(f'{threads} thread(s): {args.agents} updates one after another '
              f"{medians['one_after_another']:.1f} ms, batched {medians['batched']:.1f} ms "
              f"({rows[threads]['speedup']:.2f}x)", flush=True)
    record = {'kind': 'population_update', 'machine': machine(), 'agents': args.agents,
              'largest_parameter_difference': difference, 'threads': rows}
    print(f'largest parameter difference after one update: {difference:.2e}')
    if args.output:
        args.output.write_text(json.dumps(record, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
