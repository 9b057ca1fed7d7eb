# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Gymnasium's continuous Lunar Lander with the paper's variable wind (Table I).

Per episode, wind power W and turbulence power T come from a condition schedule:
- 'variable' (Table I): one of four bins, W in [0,5]/[5,10]/[10,15]/[15,20] with T in
  [0,0.5]/[0.5,1]/[1,1.5]/[1.5,2], chosen with probability 50/25/12.5/12.5 %; W and T are then
  uniform inside the bin;
- 'extreme': W = 20, T = 2 (the top of gymnasium's ranges);
- 'fixed': the W and T given;
- 'heavy': extreme wind on a heavier world, gravity HEAVY_GRAVITY (-11.5, a 15 % stronger pull
  than gymnasium's -10 with the same engines), a condition no training episode meets (the
  uncertainty shield's test, README).
The schedule has its own generator, seeded from the reset seed, so two agents trained with the
same seed meet the same conditions in the same episodes, whatever they do.

Each episode ends with an outcome (info['outcome']):
- 'crashed': the -100 terminal: the hull touched the ground, or |x| >= 1 (out of bounds);
- 'landed': the lander came to rest (gymnasium's +100 terminal; it wins if both happen);
- 'timed_out': truncated by the 1000-step limit.
Success = a landing: outcome 'landed' and episode return >= 200 (gymnasium's "solved"
threshold). A timed-out episode is never a success, whatever its return: hovering for 1000
steps is not landing.
"""

from typing import NamedTuple, Optional

import gymnasium as gym
from policies.seeding import rng_for

ENV_ID = 'ua2mdc/WindyLunarLander-v0'
MAX_EPISODE_STEPS = 1000
SUCCESS_RETURN = 200.0
OUTCOMES = ('crashed', 'landed', 'timed_out')
SCENARIOS = ('variable', 'extreme', 'fixed', 'heavy')
HEAVY_GRAVITY = -11.5          # gymnasium's gravity must lie in (-12, 0); its default is -10
MAX_WIND_POWER = 20.0
MAX_TURBULENCE_POWER = 2.0

# Table I: (wind range, turbulence range, probability)
TABLE_I_BINS = (
    ((0.0, 5.0), (0.0, 0.5), 0.5),
    ((5.0, 10.0), (0.5, 1.0), 0.25),
    ((10.0, 15.0), (1.0, 1.5), 0.125),
    ((15.0, 20.0), (1.5, 2.0), 0.125),
)


class WindConditions(NamedTuple):
    wind_power: float
    turbulence_power: float


def check_conditions(wind_power: float, turbulence_power: float) -> WindConditions:
    if not 0.0 <= wind_power <= MAX_WIND_POWER:
        raise ValueError(f'wind_power must lie in [0, {MAX_WIND_POWER}], got {wind_power}')
    if not 0.0 <= turbulence_power <= MAX_TURBULENCE_POWER:
        raise ValueError(
            f'turbulence_power must lie in [0, {MAX_TURBULENCE_POWER}], got {turbulence_power}')
    return WindConditions(float(wind_power), float(turbulence_power))


class ConditionSchedule:
    """Draws the wind conditions of each episode; owns its generator."""

    def __init__(self, scenario: str = 'variable', seed: int = 0,
                 wind_power: Optional[float] = None, turbulence_power: Optional[float] = None):
        if scenario not in SCENARIOS:
            raise ValueError(f'scenario must be one of {SCENARIOS}, got {scenario!r}')
        self.scenario = scenario
        if scenario == 'fixed':
            if wind_power is None or turbulence_power is None:
                raise ValueError("scenario 'fixed' needs wind_power and turbulence_power")
            self.fixed = check_conditions(wind_power, turbulence_power)
        elif scenario in ('extreme', 'heavy'):
            self.fixed = WindConditions(MAX_WIND_POWER, MAX_TURBULENCE_POWER)
        else:
            self.fixed = None
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        self.rng = rng_for(seed, 'conditions')

    def sample(self) -> WindConditions:
        if self.fixed is not None:
            return self.fixed
        probabilities = [p for _, _, p in TABLE_I_BINS]
        (w_lo, w_hi), (t_lo, t_hi), _ = TABLE_I_BINS[self.rng.choice(4, p=probabilities)]
        return WindConditions(float(self.rng.uniform(w_lo, w_hi)),
                              float(self.rng.uniform(t_lo, t_hi)))


def classify_outcome(terminated: bool, truncated: bool, lander_awake: bool) -> Optional[str]:
    """
    Outcome of a finished episode, None while it runs.

    Gymnasium terminates only on a crash or on coming to rest, and the rest check comes second, so
    it wins on a tie.
    """
    if terminated:
        return 'crashed' if lander_awake else 'landed'
    if truncated:
        return 'timed_out'
    return None


def is_success(outcome: str, episode_return: float) -> bool:
    return outcome == 'landed' and episode_return >= SUCCESS_RETURN


class WindyLunarLander(gym.Wrapper):
    """
    LunarLanderContinuous-v3 whose wind conditions change per episode (see module doc).

    info after reset: 'wind_power', 'turbulence_power'. info at the end of an episode adds
    'outcome', 'episode_return', 'episode_steps', 'success'.
    """

    def __init__(self, scenario: str = 'variable', wind_power: Optional[float] = None,
                 turbulence_power: Optional[float] = None,
                 max_episode_steps: int = MAX_EPISODE_STEPS, render_mode: Optional[str] = None):
        # wind must be enabled at construction; its strength is set per episode in reset()
        heavier = {'gravity': HEAVY_GRAVITY} if scenario == 'heavy' else {}
        env = gym.make('LunarLanderContinuous-v3', enable_wind=True, wind_power=15.0,
                       turbulence_power=1.5, max_episode_steps=max_episode_steps,
                       render_mode=render_mode, **heavier)
        super().__init__(env)
        self.schedule = ConditionSchedule(scenario, 0, wind_power, turbulence_power)
        self.conditions = self.schedule.sample()
        self._return = 0.0
        self._steps = 0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Options may carry 'wind_power' and 'turbulence_power' to override the schedule."""
        if seed is not None:
            self.schedule.reseed(seed)
        options = dict(options or {})
        if 'wind_power' in options or 'turbulence_power' in options:
            self.conditions = check_conditions(options.pop('wind_power', 0.0),
                                               options.pop('turbulence_power', 0.0))
        else:
            self.conditions = self.schedule.sample()
        lander = self.env.unwrapped
        lander.wind_power, lander.turbulence_power = self.conditions
        obs, info = self.env.reset(seed=seed, options=options or None)
        self._return, self._steps = 0.0, 0
        info.update(self.conditions._asdict())
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._steps += 1
        outcome = classify_outcome(terminated, truncated, self.env.unwrapped.lander.awake)
        if outcome is not None:
            info.update(outcome=outcome, episode_return=self._return, episode_steps=self._steps,
                        success=is_success(outcome, self._return), **self.conditions._asdict())
        return obs, reward, terminated, truncated, info


def register_env() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point='sim_bridge.windy_lander:WindyLunarLander')


register_env()
