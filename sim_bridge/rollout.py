# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The in-process episode loop: an agent flies one episode of a gymnasium env.

The agent is driven through its push interface (act / store / train_step), exactly as the ROS
trainer drives it, so in-process training and training through ROS run the same algorithm.
"""

import math
from typing import Dict, List, NamedTuple, Optional

import numpy as np
from policies.agent import OffPolicyAgent
from policies.buffer import Transition


class EpisodeRecord(NamedTuple):
    episode_return: float
    steps: int
    outcome: str
    success: bool
    wind_power: float
    turbulence_power: float
    mean_epistemic_std: float
    mean_cvar: float               # mean over decisions of the chosen action's mean CVaR (Q)
    metrics: Dict[str, float]      # mean of each update metric over the episode
    shield_fraction: float = 0.0   # decisions the uncertainty shield made, over all decisions


def run_episode(env, agent: OffPolicyAgent, explore: bool, learn: bool,
                seed: Optional[int] = None, decision_overrides: Optional[dict] = None,
                observer=None) -> EpisodeRecord:
    """
    Fly one episode.

    learn=True stores every transition and runs one update per step (Algorithm 1); explore selects
    the agent's exploration (training) or deployment mode. observer (optional) sees the flight:
    observer.on_reset(obs, info) once, then observer.on_step(obs, action, diagnostics, reward,
    next_obs, terminated, truncated, info) each step
    (ua2mdc_ros.logs.recording.EpisodeRecorder writes it to a recording).
    """
    obs, info = env.reset(seed=seed)
    if observer is not None:
        observer.on_reset(obs, info)
    overrides = decision_overrides or {}
    epistemic: List[float] = []
    cvar: List[float] = []
    shielded = 0
    sums: Dict[str, float] = {}
    counts: Dict[str, int] = {}
    while True:
        action, diagnostics = agent.act(obs, explore=explore, **overrides)
        epistemic.append(diagnostics.epistemic_std)
        cvar.append(diagnostics.cvar_mean)
        shielded += int(diagnostics.shield > 0)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if observer is not None:
            observer.on_step(obs, action, diagnostics, reward, next_obs, terminated, truncated,
                             info)
        if learn:
            agent.store(Transition(obs, action, reward, next_obs, terminated, truncated))
            metrics = agent.train_step()
            for key, value in (metrics or {}).items():
                if math.isfinite(value):
                    sums[key] = sums.get(key, 0.0) + value
                    counts[key] = counts.get(key, 0) + 1
        obs = next_obs
        if terminated or truncated:
            break
    return EpisodeRecord(
        episode_return=float(info['episode_return']),
        steps=int(info['episode_steps']),
        outcome=str(info['outcome']),
        success=bool(info['success']),
        # a vehicle without wind (the point mass) has none to report
        wind_power=float(info.get('wind_power', math.nan)),
        turbulence_power=float(info.get('turbulence_power', math.nan)),
        mean_epistemic_std=float(np.mean(epistemic)),
        mean_cvar=float(np.mean(cvar)),
        metrics={key: sums[key] / counts[key] for key in sums},
        shield_fraction=shielded / len(epistemic),
    )
