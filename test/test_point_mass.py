# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The second simulated vehicle: its dynamics against the formulas of its docstring."""


import numpy as np
import pytest
from sim_bridge import point_mass
from sim_bridge.bridge import make_vehicle, VehicleBridge
from sim_bridge.point_mass import PointMass


def test_one_step_follows_the_semi_implicit_euler_formula():
    env = PointMass()
    obs, _ = env.reset(seed=3)
    p0 = obs[:2].astype(np.float64)
    assert obs.shape == (5,) and obs[2:].tolist() == [0.0, 0.0, 1.0]
    assert np.all(np.abs(p0) <= 1.0)
    action = np.array([1.5, 2.5])
    obs, reward, terminated, truncated, info = env.step(action)
    v1 = (action - [0.0, 1.0]) * 0.1            # gravity 1, dt 0.1
    p1 = p0 + v1 * 0.1
    assert obs[:4] == pytest.approx(np.concatenate([p1, v1]), abs=1e-6)
    assert obs[4] == pytest.approx(1 - 1 / 60)
    assert reward == pytest.approx(-(p1 @ p1 + 0.1 * v1 @ v1))
    assert not terminated and not truncated and info == {}


def test_actions_are_clipped_to_the_vehicles_bounds():
    env = PointMass()
    env.reset(seed=0)
    env.position = np.zeros(2)
    obs, *_ = env.step([100.0, -100.0])          # -> [2, -1]
    assert obs[2:4] == pytest.approx([0.2, -0.2])


def test_walls_stop_the_mass_and_episodes_end_landed_or_timed_out():
    env = PointMass()
    env.reset(seed=0)
    env.position, env.velocity = np.array([2.99, 0.0]), np.array([1.0, 0.0])
    obs, reward, terminated, _, info = env.step([2.0, 1.0])   # would pass x = 3
    assert obs[0] == 3.0 and obs[2] == 0.0 and not terminated and info == {}
    assert reward == pytest.approx(-9.0)

    env.reset(seed=0)
    env.position, env.velocity = np.array([0.01, 0.0]), np.zeros(2)
    _, reward, terminated, _, info = env.step([0.0, 1.0])   # hover: at rest at the goal
    assert terminated and info['outcome'] == 'landed' and info['success']
    assert reward == pytest.approx(10.0 - 0.01 ** 2)

    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        env.position, env.velocity = np.array([2.0, 2.0]), np.zeros(2)  # never rests
        _, _, terminated, truncated, info = env.step([0.0, 1.0])
        steps += 1
        assert not terminated
    assert steps == point_mass.MAX_STEPS and info['outcome'] == 'timed_out'
    assert info['episode_steps'] == steps


def test_the_bridge_flies_the_point_mass_with_its_own_sizes_and_fallback():
    bridge = VehicleBridge(make_vehicle('point_mass'), seed=4, episode_limit=1)
    start = bridge.start_episode()
    assert start == {'event': 'start', 'episode': 1, 'observation_size': 5,
                     'action_low': [-2.0, -1.0], 'action_high': [2.0, 3.0],
                     'can_validate': False}   # no validation env given
    # no fallback given: the middle of the bounds
    assert bridge.fallback_command.tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match='bounds'):
        bridge.check_command([0.0, -2.0])
    output = bridge.step(None)
    assert output.transition[1].tolist() == [0.0, 1.0] and bridge.fallbacks == 1
    assert len(bridge.odometry()) == 6
