# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The windy Lunar Lander: Table I schedule, seeding, outcomes, gymnasium compliance."""

import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import numpy as np
import pytest
from sim_bridge.windy_lander import (classify_outcome, ConditionSchedule, ENV_ID, is_success,
                                     WindyLunarLander)


def test_table_one_proportions_and_ranges():
    schedule = ConditionSchedule('variable', seed=123)
    draws = np.array([schedule.sample() for _ in range(40_000)])
    wind, turbulence = draws[:, 0], draws[:, 1]
    bins = np.digitize(wind, [5.0, 10.0, 15.0])
    expected = [0.5, 0.25, 0.125, 0.125]
    for b, p in enumerate(expected):
        share = np.mean(bins == b)
        # binomial std for 40,000 draws is at most 0.0025
        assert abs(share - p) < 0.01, (b, share)
        inside = turbulence[bins == b]
        assert inside.min() >= 0.5 * b - 1e-9 and inside.max() <= 0.5 * (b + 1) + 1e-9
    assert wind.min() >= 0.0 and wind.max() <= 20.0
    # uniform within a bin: the mean of the first bin's wind is 2.5
    assert abs(wind[bins == 0].mean() - 2.5) < 0.05


def test_same_seed_same_schedule_other_seed_other_schedule():
    a = [ConditionSchedule('variable', seed=7).sample() for _ in range(1)]
    s1, s2, s3 = (ConditionSchedule('variable', seed=s) for s in (7, 7, 8))
    seq1 = [s1.sample() for _ in range(50)]
    assert seq1 == [s2.sample() for _ in range(50)]
    assert seq1 != [s3.sample() for _ in range(50)]
    assert a[0] == seq1[0]


def test_env_episode_conditions_follow_the_seeded_schedule():
    """Same seed: same conditions in the same episodes whatever the actions were."""
    def conditions(seed, action_scale):
        env = WindyLunarLander()
        seen = []
        for episode in range(3):
            _, info = env.reset(seed=seed if episode == 0 else None)
            seen.append((info['wind_power'], info['turbulence_power']))
            done = False
            rng = np.random.default_rng(episode)
            while not done:
                action = rng.uniform(-1, 1, 2) * action_scale
                _, _, terminated, truncated, _ = env.step(action.astype(np.float32))
                done = terminated or truncated
        return seen
    assert conditions(3, 1.0) == conditions(3, 0.2)


def test_scenarios_extreme_and_fixed():
    assert ConditionSchedule('extreme').sample() == (20.0, 2.0)
    assert ConditionSchedule('fixed', wind_power=3.0, turbulence_power=0.5).sample() == (3.0, 0.5)
    with pytest.raises(ValueError):
        ConditionSchedule('fixed', wind_power=30.0, turbulence_power=0.5)
    with pytest.raises(ValueError):
        ConditionSchedule('stormy')


def test_registered_env_passes_gymnasium_checker():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped)
    check_env(env)
    env.close()


def test_outcome_rules():
    assert classify_outcome(True, False, lander_awake=True) == 'crashed'
    assert classify_outcome(True, False, lander_awake=False) == 'landed'
    assert classify_outcome(False, True, lander_awake=True) == 'timed_out'
    assert classify_outcome(False, False, lander_awake=True) is None
    assert is_success('landed', 200.0)
    assert not is_success('crashed', 250.0) and not is_success('landed', 199.9)
    assert not is_success('timed_out', 250.0)  # hovering until the time limit is no landing


def test_crash_is_the_minus_100_terminal():
    """
    Engines off from the start.

    The lander falls and the episode ends as a crash, with the -100 terminal reward, or comes to
    rest as a landing with +100.
    """
    env = WindyLunarLander('fixed', wind_power=0.0, turbulence_power=0.0)
    env.reset(seed=0)
    while True:
        _, reward, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        if terminated or truncated:
            break
    assert terminated
    assert (info['outcome'], reward) in (('crashed', -100), ('landed', 100))


def test_the_heavy_scenario_is_extreme_wind_under_stronger_gravity():
    from sim_bridge.windy_lander import HEAVY_GRAVITY, WindyLunarLander
    speeds = {}
    for scenario in ('extreme', 'heavy'):
        env = WindyLunarLander(scenario)
        _, info = env.reset(seed=1)
        assert (info['wind_power'], info['turbulence_power']) == (20.0, 2.0)
        for _ in range(30):
            obs, *_ = env.step(np.zeros(2, np.float32))
        speeds[scenario] = obs[3]          # vertical velocity, engines off
        assert env.unwrapped.world.gravity[1] == (HEAVY_GRAVITY if scenario == 'heavy'
                                                  else -10.0)
        env.close()
    # free fall for 30 steps: the heavier world falls faster, by about its gravity's ratio
    assert speeds['heavy'] < speeds['extreme'] < 0
    assert speeds['heavy'] / speeds['extreme'] == pytest.approx(HEAVY_GRAVITY / -10.0, rel=0.1)
