# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
An animated GIF of one extreme-wind landing, with what the policy felt drawn beside it.

    python scripts/make_landing_gif.py            # the shipped policy -> results/landing.gif
    python scripts/make_landing_gif.py CHECKPOINT --output my.gif

The episode is the first extreme-wind evaluation episode of `evaluate` (its seed and its torch
seed), not one picked for looks. Beside the lander: the chosen action's mean CVaR over the
critics (the line) with +- its epistemic spread (the band), and the current values. One frame
every second step (25 frames/s: real time at the env's 50 Hz), at half size.
"""

import argparse
from pathlib import Path
import sys

import numpy as np
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.cpu import configure_cpu  # noqa: E402
from policies.files.checkpoint import agent_from_checkpoint, read_checkpoint  # noqa: E402
from sim_bridge.windy_lander import WindyLunarLander  # noqa: E402
import torch  # noqa: E402
from ua2mdc_ros.tools.evaluate import DEFAULT_EVAL_SEED, episode_seed  # noqa: E402

PANEL_WIDTH = 300
STEP_EVERY = 2


def fly(checkpoint: Path, max_steps: int = 1000):
    """-> (frames, [(cvar_mean, epistemic_std)], end info) of the episode."""
    agent = agent_from_checkpoint(read_checkpoint(checkpoint), seed=DEFAULT_EVAL_SEED,
                                  buffer_size=1)
    env = WindyLunarLander('extreme', render_mode='rgb_array')
    seed = episode_seed(DEFAULT_EVAL_SEED + 1, 0)   # evaluate's first extreme episode
    torch.manual_seed(seed)
    obs, info = env.reset(seed=seed)
    frames, terms = [], []
    for step in range(max_steps):
        action, diagnostics = agent.act(obs, explore=False)
        terms.append((diagnostics.cvar_mean, diagnostics.epistemic_std))
        if step % STEP_EVERY == 0:
            frames.append(env.render())
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            frames.append(env.render())
            break
    env.close()
    return frames, terms, info


def panel(terms, upto: int, height: int, info: dict) -> Image.Image:
    """Draw the CVaR line with its epistemic band over the steps so far, and the values now."""
    image = Image.new('RGB', (PANEL_WIDTH, height), 'white')
    draw = ImageDraw.Draw(image)
    values = np.array(terms)
    low = float((values[:, 0] - values[:, 1]).min())
    high = float((values[:, 0] + values[:, 1]).max())
    top, bottom, left, right = 60, height - 30, 10, PANEL_WIDTH - 10

    def y(v):
        return bottom - (v - low) / max(high - low, 1e-6) * (bottom - top)

    def x(i):
        return left + i / max(len(terms) - 1, 1) * (right - left)
    shown = values[:upto + 1]
    band = [(x(i), y(m + s)) for i, (m, s) in enumerate(shown)] + \
        [(x(i), y(m - s)) for i, (m, s) in reversed(list(enumerate(shown)))]
    if len(band) > 2:
        draw.polygon(band, fill=(255, 200, 150))
    if len(shown) > 1:
        draw.line([(x(i), y(m)) for i, (m, _) in enumerate(shown)], fill=(200, 60, 0), width=2)
    mean, spread = values[upto]
    draw.text((left, 8), f'mean CVaR (alpha) {mean:7.1f}', fill='black')
    draw.text((left, 24), f'epistemic spread {spread:7.2f}', fill='black')
    draw.text((left, 40), f'step {upto}   wind 20 / turbulence 2', fill='black')
    if upto == len(terms) - 1 and 'outcome' in info:
        draw.text((left, bottom + 8), f"{info['outcome']}, return {info['episode_return']:.0f}",
                  fill='black')
    return image


def make_gif(checkpoint: Path, output: Path, max_steps: int = 1000) -> int:
    """Write the GIF; -> its number of frames."""
    frames, terms, info = fly(checkpoint, max_steps)
    images = []
    for index, frame in enumerate(frames):
        step = min(index * STEP_EVERY, len(terms) - 1)
        lander = Image.fromarray(frame)
        both = Image.new('RGB', (lander.width + PANEL_WIDTH, lander.height), 'white')
        both.paste(lander, (0, 0))
        both.paste(panel(terms, step, lander.height, info), (lander.width, 0))
        images.append(both.resize((both.width // 2, both.height // 2)))
    output.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(output, save_all=True, append_images=images[1:],
                   duration=1000 * STEP_EVERY // 50, loop=0)
    return len(images)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoint', type=Path, nargs='?',
                        default=ROOT / 'models' / 'ua2mdc_lander.pt')
    parser.add_argument('--output', type=Path, default=ROOT / 'results' / 'landing.gif')
    parser.add_argument('--max-steps', type=int, default=1000)
    args = parser.parse_args(argv)
    configure_cpu(1)
    count = make_gif(args.checkpoint, args.output, args.max_steps)
    print(f'make_landing_gif: {count} frames -> {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
