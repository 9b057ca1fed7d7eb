# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Simulator side: the windy Lunar Lander (gymnasium) and its condition schedule."""

from sim_bridge.windy_lander import (classify_outcome, ConditionSchedule, ENV_ID, is_success,
                                     WindConditions, WindyLunarLander)

__all__ = ['ENV_ID', 'ConditionSchedule', 'WindConditions', 'WindyLunarLander',
           'classify_outcome', 'is_success']
