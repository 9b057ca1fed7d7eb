# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A second vehicle: a point mass under gravity that must come to rest at a goal.

Not a lander: 5 observations, 2 actions with bounds other than [-1, 1], an episode of at most
60 steps. It exists to show that the nodes serve any vehicle that speaks the interface (and to
train one in seconds in the tests). The dynamics, per step of DT seconds (semi-implicit Euler):

    v <- v + (a - [0, GRAVITY]) * DT,    p <- p + v * DT,    a in [-2, 2] x [-1, 3]

Observation [x, y, vx, vy, time_left] (time_left = 1 - steps / MAX_STEPS). The goal is the
origin. Reward per step: -(|p|^2 + 0.1 |v|^2); +10 on coming to rest at the goal
(|p| < REST_RADIUS and |v| < REST_SPEED), which ends the episode as 'landed' (a success);
MAX_STEPS ends it as 'timed_out'. Walls at |x|, |y| = BOX stop the mass (that velocity
component becomes 0): no early exit, so reaching the goal is always worth more than any
alternative. Starts are uniform in [-1, 1]^2 at rest.
"""

from typing import Optional

import gymnasium as gym
from gymnasium import spaces
import numpy as np

DT = 0.1
GRAVITY = 1.0
MAX_STEPS = 60
BOX = 3.0
REST_RADIUS = 0.15
REST_SPEED = 0.15
ACTION_LOW = np.array([-2.0, -1.0], dtype=np.float32)
ACTION_HIGH = np.array([2.0, 3.0], dtype=np.float32)


class PointMass(gym.Env):
    """
    Info at the end of an episode.

    'outcome', 'episode_return', 'episode_steps', 'success', as WindyLunarLander gives them.
    """

    def __init__(self):
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5,), dtype=np.float32)
        self.position = np.zeros(2)
        self.velocity = np.zeros(2)
        self.steps = 0
        self.episode_return = 0.0

    def _observation(self) -> np.ndarray:
        time_left = 1.0 - self.steps / MAX_STEPS
        return np.array([*self.position, *self.velocity, time_left], dtype=np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-1.0, 1.0, size=2)
        self.velocity = np.zeros(2)
        self.steps = 0
        self.episode_return = 0.0
        return self._observation(), {}

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), ACTION_LOW, ACTION_HIGH)
        self.velocity = self.velocity + (action - np.array([0.0, GRAVITY])) * DT
        self.position = self.position + self.velocity * DT
        at_wall = np.abs(self.position) > BOX
        self.position = np.clip(self.position, -BOX, BOX)
        self.velocity = np.where(at_wall, 0.0, self.velocity)
        self.steps += 1
        reward = -(self.position @ self.position + 0.1 * self.velocity @ self.velocity)
        outcome = None
        if np.linalg.norm(self.position) < REST_RADIUS and \
                np.linalg.norm(self.velocity) < REST_SPEED:
            reward, outcome = reward + 10.0, 'landed'
        elif self.steps >= MAX_STEPS:
            outcome = 'timed_out'
        self.episode_return += float(reward)
        info = {}
        if outcome is not None:
            info = {'outcome': outcome, 'episode_return': self.episode_return,
                    'episode_steps': self.steps, 'success': outcome == 'landed'}
        terminated = outcome == 'landed'
        return self._observation(), float(reward), terminated, outcome == 'timed_out', info

    def odometry(self):
        """(x, y, angle, vx, vy, angular velocity) for the bridge's odom topic."""
        return (float(self.position[0]), float(self.position[1]), 0.0,
                float(self.velocity[0]), float(self.velocity[1]), 0.0)
