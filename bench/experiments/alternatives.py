# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Speed-ups that were tried and not adopted, each measured against the code as it is.

    python bench/experiments/alternatives.py [--rounds 5] [--output records/NN_alternatives.json]

Each row times the adopted way and the alternative on the same inputs in one process, in
alternating rounds (median of each round's median), with one thread and policies.cpu's
settings, and checks that both compute the same thing. The alternatives live here, not in
policies/, because they lost:
- critic_backward: a hand-written backward for the whole critic ensemble (one
  torch.autograd.Function over one flat parameter tensor, weight gradients written straight
  into the flat gradient, the ReLU masks read from the saved activations) against autograd
  through the module; one critic step (forward, loss, backward, Adam), at the paper's sizes and
  at tiny sizes, where only the per-op overhead is left;
- flat_adam: fused Adam over one flattened parameter against fused Adam over the critic's
  per-layer tensors (the step, plus for the flat one the copy that gathers autograd's
  per-layer gradients into its flat gradient);
- compiled_actor_loss: torch.compile of the actor's loss (noisy actor, the critics, CVaR) and
  its backward, against eager;
- compiled_target: torch.compile of the no-grad target path (target actor, target critics,
  r + gamma (1 - d) Z'), against eager, the noise drawn outside so both see the same draws.
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import time
import warnings

HERE = Path(__file__).resolve().parent
# the package (the repository root) and bench/ (core, machine)
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

import core  # noqa: E402
from machine import machine  # noqa: E402
import numpy as np  # noqa: E402
from policies.cpu import configure_cpu  # noqa: E402
from policies.losses import cvar_from_quantiles  # noqa: E402
from policies.networks import EnsembleCritic, NoisyLinear  # noqa: E402
import torch  # noqa: E402


def alternate(adopted, alternative, rounds: int, reps: int) -> dict:
    """Median ms of each, over rounds that alternate which goes first."""
    times = {'adopted': [], 'alternative': []}
    for r in range(rounds):
        order = [('adopted', adopted), ('alternative', alternative)]
        for name, fn in (order if r % 2 == 0 else order[::-1]):
            times[name].append(core.median_seconds(fn, reps) * 1e3)
    adopted_ms = statistics.median(times['adopted'])
    alternative_ms = statistics.median(times['alternative'])
    return {'adopted_ms': adopted_ms, 'alternative_ms': alternative_ms,
            'alternative_over_adopted': alternative_ms / adopted_ms, 'rounds': times}


# -- a hand-written backward for the critic ensemble -----------------------------------------
def _layer_views(flat: torch.Tensor, shapes):
    views, offset = [], 0
    for shape in shapes:
        size = int(np.prod(shape))
        views.append(flat[offset:offset + size].view(shape))
        offset += size
    return views


class _EnsembleMLP(torch.autograd.Function):
    """(B, in) -> (E, B, out) through E ReLU MLPs whose weights are views of one flat tensor."""

    @staticmethod
    def forward(ctx, x, flat, shapes):
        params = _layer_views(flat, shapes)
        h = x.expand(shapes[0][0], -1, -1)
        saved = [h]
        for index in range(0, len(params), 2):
            h = torch.baddbmm(params[index + 1], h, params[index])
            if index + 2 < len(params):
                h = h.relu_()
                saved.append(h)
        ctx.shapes = shapes
        ctx.save_for_backward(flat, *saved)
        return h

    @staticmethod
    def backward(ctx, grad):
        flat, *inputs = ctx.saved_tensors
        params = _layer_views(flat, ctx.shapes)
        grad_flat = torch.empty_like(flat)
        grads = _layer_views(grad_flat, ctx.shapes)
        for layer in reversed(range(len(inputs))):
            x = inputs[layer]
            torch.bmm(x.transpose(1, 2), grad, out=grads[2 * layer])          # dL/dW
            torch.sum(grad, dim=1, keepdim=True, out=grads[2 * layer + 1])    # dL/db
            if layer:
                grad = torch.bmm(grad, params[2 * layer].transpose(1, 2))
                grad = torch.ops.aten.threshold_backward(grad, x, 0.0)       # ReLU mask
        return None, grad_flat, None


def critic_backward(rounds: int, hidden: int, batch: int) -> dict:
    torch.manual_seed(0)
    ensemble, quantiles, obs_dim, action_dim = 5, 16, 8, 2
    module = EnsembleCritic(obs_dim, action_dim, (hidden, hidden), ensemble, quantiles)
    shapes = [tuple(p.shape) for p in module.parameters()]
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in module.parameters()]))
    module_adam = torch.optim.Adam(module.parameters(), lr=5e-4, fused=True)
    flat_adam = torch.optim.Adam([flat], lr=5e-4, fused=True)
    obs, action = torch.randn(batch, obs_dim), torch.rand(batch, action_dim) * 2 - 1
    target = torch.randn(ensemble, batch, quantiles)

    def module_step():
        loss = ((module(obs, action) - target) ** 2).mean()
        module_adam.zero_grad(set_to_none=True)
        loss.backward()
        module_adam.step()
        return loss

    def handwritten_step():
        loss = ((_EnsembleMLP.apply(torch.cat([obs, action], -1), flat, shapes)
                 - target) ** 2).mean()
        flat_adam.zero_grad(set_to_none=True)
        loss.backward()
        flat_adam.step()
        return loss

    # the same maths: three steps from the same weights give the same losses
    losses = [(module_step().item(), handwritten_step().item()) for _ in range(3)]
    worst = max(abs(a - b) / abs(a) for a, b in losses)
    return {**alternate(module_step, handwritten_step, rounds, 200),
            'hidden': hidden, 'batch': batch, 'largest_relative_loss_difference': worst}


def flat_adam(rounds: int) -> dict:
    torch.manual_seed(0)
    module = EnsembleCritic(8, 2, (256, 256), 5, 16)
    for p in module.parameters():
        p.grad = torch.randn_like(p) * 1e-3
    grads = [p.grad.reshape(-1) for p in module.parameters()]
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in module.parameters()]))
    flat.grad = torch.cat(grads)
    per_tensor = torch.optim.Adam(module.parameters(), lr=5e-4, fused=True)
    one_tensor = torch.optim.Adam([flat], lr=5e-4, fused=True)

    def one_tensor_step():
        # autograd leaves one gradient per layer: gathering them into the flat one is a copy
        torch.cat(grads, out=flat.grad)
        one_tensor.step()

    result = alternate(per_tensor.step, one_tensor_step, rounds, 300)
    result['max_parameter_difference'] = float((flat.detach() - torch.cat(
        [p.detach().reshape(-1) for p in module.parameters()])).abs().max())
    return result


def compiled_actor_loss(rounds: int) -> dict:
    agent = core.filled_agent('ua2mdc', warmup_updates=30)
    batch = agent.buffer.sample(agent.config.batch_size)
    actor_parameters = list(agent.actor.parameters())

    def actor_loss(obs):
        return -cvar_from_quantiles(agent.critic(obs, agent.actor(obs)),
                                    agent.config.cvar_alpha).mean()

    compiled = torch.compile(actor_loss)

    def step(loss_fn):
        agent.actor_optimizer.zero_grad(set_to_none=True)
        loss_fn(batch.obs).backward(inputs=actor_parameters)

    return alternate(lambda: step(actor_loss), lambda: step(compiled), rounds, 100)


def compiled_target(rounds: int) -> dict:
    agent = core.filled_agent('ua2mdc', warmup_updates=30)
    batch = agent.buffer.sample(agent.config.batch_size)
    layers = agent.actor_target.layers
    gamma = agent.config.gamma
    noise = [(NoisyLinear.scaled_noise((1, 1, layer.in_features)),
              NoisyLinear.scaled_noise((1, 1, layer.out_features))) for layer in layers]

    @torch.no_grad()
    def target(next_obs, reward, terminated):
        x = next_obs.unsqueeze(0)
        for index, (layer, (eps_in, eps_out)) in enumerate(zip(layers, noise)):
            x = layer(x, eps_in, eps_out)
            x = torch.tanh(x) if index == len(layers) - 1 else x.relu_()
        next_quantiles = agent.critic_target(next_obs, x[0])
        return reward.view(1, -1, 1) + gamma * (1.0 - terminated).view(1, -1, 1) * next_quantiles

    compiled = torch.compile(target)
    args = (batch.next_obs, batch.reward, batch.terminated)
    eager_value, compiled_value = target(*args), compiled(*args)
    result = alternate(lambda: target(*args), lambda: compiled(*args), rounds, 200)
    result['largest_relative_difference'] = float(
        ((eager_value - compiled_value).abs() / eager_value.abs().clamp(min=1e-6)).max())
    return result


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--output', type=Path)
    args = parser.parse_args()
    configure_cpu(1)
    warnings.filterwarnings('ignore')
    started = time.time()
    rows = {}
    for name, run in (('critic_backward', lambda: critic_backward(args.rounds, 256, 128)),
                      ('critic_backward_tiny', lambda: critic_backward(args.rounds, 8, 4)),
                      ('flat_adam', lambda: flat_adam(args.rounds)),
                      ('compiled_actor_loss', lambda: compiled_actor_loss(args.rounds)),
                      ('compiled_target', lambda: compiled_target(args.rounds))):
        rows[name] = run()
        print(f"{name}: adopted {rows[name]['adopted_ms']:.3f} ms, alternative "
              f"{rows[name]['alternative_ms']:.3f} ms "
              f"({rows[name]['alternative_over_adopted']:.2f}x)  [{time.time() - started:.0f} s]",
              flush=True)
    if args.output:
        record = {'kind': 'alternatives', 'threads': 1, 'rows': rows, 'machine': machine()}
        args.output.write_text(json.dumps(record, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
