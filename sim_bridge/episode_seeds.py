# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Every fixed scenario seed of the project, in one place, each with the one job it has.

A scenario seed S gives its episodes the seeds episode_seed(S, i), i = 0, 1, ...; a scenario's
extreme-wind episodes use S + 1 (and the heavy lander S + 2). Training uses seeds 0-4. Each set
below was fixed before the runs that use it and serves one purpose only, so no choice (a
threshold, a checkpoint, a seed) is ever made on episodes that later report on it.
"""

import numpy as np

TRAINING_SEEDS = tuple(range(5))
EVALUATION_SEED = 5000          # the long-standing evaluation (continuity rows): 5000-5002
SHIELD_CALIBRATION_SEED = 6000  # the shield's threshold (ua2mdc_ros.tools.calibrate_shield)
ALARM_CALIBRATION_SEED = 6500   # reserved: fitting a crash alarm on flight logs
CROWD_CALIBRATION_SEED = 6800  # a crowd's gate candidates (scripts/crowd_search.py)
SHIELD_DESIGN_SEED = 7000       # choosing the shield's design (scripts/shield_design.py)
VALIDATION_SEED = 8000          # validation while training: best.pt and --until-safe
SELECTION_SEED = 8500           # the fresh, larger validation set that picks the shipped policy
TEST_SEED = 9000                # test episodes, flown once after every choice is made
# the crowd's test episodes (heavy: 9202), flown once after every choice; 9000 / 9001 stay
# the continuity row
CROWD_TEST_SEED = 9200
SELECTION_EPISODES = 200        # per scenario: each candidate's selection episodes
TEST_EPISODES = 500             # per scenario: each validated run's test episodes
# a validation's two halves: normal conditions, then the hardest (VALIDATION_SEED + 1)
VALIDATION_SCENARIOS = ('variable', 'extreme')

FIXED_SEEDS = {
    'evaluation': EVALUATION_SEED, 'shield calibration': SHIELD_CALIBRATION_SEED,
    'alarm calibration': ALARM_CALIBRATION_SEED, 'shield design': SHIELD_DESIGN_SEED,
    'validation': VALIDATION_SEED, 'selection': SELECTION_SEED, 'test': TEST_SEED,
    'crowd calibration': CROWD_CALIBRATION_SEED, 'crowd test': CROWD_TEST_SEED,
}


def episode_seed(scenario_seed: int, episode: int) -> int:
    """
    Return the seed of episode `episode` of a scenario seed.

    Independent streams per (scenario seed, episode), never equal to a small training seed in
    practice.
    """
    return int(np.random.SeedSequence([scenario_seed, episode]).generate_state(1)[0])


def validation_episodes(episodes: int, seed: int = VALIDATION_SEED) -> list:
    """
    Return a validation's episodes, in the order they are flown: [(scenario, episode seed)].

    episodes // 2 of each of VALIDATION_SCENARIOS, the k-th scenario on scenario seed seed + k:
    what `train --validate-every` flies, and what a vehicle flies on a trainer's request.
    """
    per_scenario = episodes // 2
    return [(scenario, episode_seed(seed + offset, i))
            for offset, scenario in enumerate(VALIDATION_SCENARIOS) for i in range(per_scenario)]
