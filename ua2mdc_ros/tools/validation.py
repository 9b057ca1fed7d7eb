# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Validation while training: fly the current policy on fixed episodes, keep the best, stop once safe.

Every `validate_every` training episodes, `train` flies the policy in deployment mode (as
`evaluate` and the policy node fly it) on half variable-wind, half extreme-wind validation episodes
(sim_bridge.episode_seeds.VALIDATION_SEED, + 1 for extreme wind). Validation neither learns
nor touches the training streams: it builds its own envs, seeds torch per episode itself, and the
training run's own torch generator is swapped back in before the next training episode.

The rule that keeps best.pt and says when a run is safe is ua2mdc_ros.runtime.validation_rule.
"""

from sim_bridge.bridge import make_vehicle
from sim_bridge.episode_seeds import VALIDATION_SCENARIOS, VALIDATION_SEED
from ua2mdc_ros.runtime.validation_rule import score, Validation
from ua2mdc_ros.tools.evaluate import evaluate_scenario


def validate(agent, episode: int, episodes: int, seed: int = VALIDATION_SEED,
             vehicle: str = 'lander') -> Validation:
    """
    Fly episodes // 2 variable-wind and episodes // 2 extreme-wind validation episodes.

    The episodes of sim_bridge.episode_seeds.validation_episodes; vehicle: one of
    sim_bridge.bridge.VEHICLES (the point mass flies both halves in its one condition).
    """
    per_scenario = episodes // 2
    scores = [score(evaluate_scenario(agent, scenario, per_scenario, seed + offset, scenario,
                                      {}, quiet=True, env=make_vehicle(vehicle, scenario)))
              for offset, scenario in enumerate(VALIDATION_SCENARIOS)]
    return Validation(episode, per_scenario, *scores)
