# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""The validation rules of train: which validation is best, when a run is safe."""

from sim_bridge import episode_seeds
from ua2mdc_ros.runtime.validation_rule import (ScenarioScore, TrainingWindowTracker, Validation,
                                                ValidationTracker)


def validation(episode, variable, extreme, n=25):
    """Make a validation from (crashes, successes, mean return) per scenario."""
    return Validation(episode, n, ScenarioScore(*variable), ScenarioScore(*extreme))


def test_fewest_crashes_win_then_successes_then_return():
    tracker = ValidationTracker()
    assert tracker.add(validation(50, (3, 20, 200.0), (5, 15, 150.0)))      # first: best
    assert not tracker.add(validation(100, (4, 24, 280.0), (5, 20, 250.0)))  # more crashes
    assert tracker.add(validation(150, (2, 18, 100.0), (5, 10, 90.0)))      # 7 < 8 crashes
    assert tracker.add(validation(200, (7, 22, 100.0), (0, 20, 90.0)))      # 7 crashes, more wins
    assert not tracker.add(validation(250, (7, 22, 99.0), (0, 20, 90.0)))   # tie, lower return
    assert not tracker.add(validation(300, (7, 22, 100.0), (0, 20, 90.0)))  # a tie keeps the old
    assert tracker.best.episode == 200


def test_safe_means_no_crash_and_ninety_percent_successes_in_each_scenario():
    assert validation(1, (0, 23, 240.0), (0, 23, 230.0)).safe()     # 23 of 25 >= 22.5
    assert not validation(1, (0, 22, 240.0), (0, 25, 230.0)).safe()  # 22 of 25 < 90 %
    assert not validation(1, (0, 25, 240.0), (1, 24, 230.0)).safe()  # one crash


def test_two_safe_validations_in_a_row_are_needed_and_a_miss_starts_again():
    tracker = ValidationTracker()
    safe, unsafe = ((0, 25, 250.0), (0, 25, 250.0)), ((1, 24, 250.0), (0, 25, 250.0))
    tracker.add(validation(50, *safe))
    assert not tracker.safe_enough
    tracker.add(validation(100, *unsafe))
    tracker.add(validation(150, *safe))
    assert not tracker.safe_enough
    tracker.add(validation(200, *safe))
    assert tracker.safe_enough


def test_the_tracker_round_trips_through_its_state():
    tracker = ValidationTracker()
    tracker.add(validation(50, (1, 20, 123.5), (2, 18, 99.25)))
    tracker.add(validation(100, (0, 25, 250.0), (0, 24, 240.0)))
    again = ValidationTracker()
    again.load_state_dict(tracker.state_dict())
    assert again.best == tracker.best and again.safe_in_a_row == 1


def test_every_fixed_seed_set_is_its_own():
    # each scenario seed S also owns S + 1 (extreme wind) and S + 2 (heavy lander)
    owned = [set(range(s, s + 3)) for s in episode_seeds.FIXED_SEEDS.values()]
    assert all(not a & b for i, a in enumerate(owned) for b in owned[i + 1:])
    assert not set().union(*owned) & set(episode_seeds.TRAINING_SEEDS)
    assert episode_seeds.VALIDATION_SEED not in (episode_seeds.EVALUATION_SEED,
                                                 episode_seeds.TEST_SEED)


def test_the_weaker_rule_keeps_the_training_window_with_fewest_crashes_then_successes():
    """Windows of 4 episodes (crashed, success), judged once full; a tie keeps the older."""
    tracker = TrainingWindowTracker(window=4)
    flown = [(True, False), (False, True), (False, False)]        # not yet a full window
    assert not any(tracker.add(*episode) for episode in flown)
    assert tracker.add(False, True)       # episodes 1-4: 1 crash, 2 successes: the first
    assert tracker.best == {'episode': 4, 'crashes': 1, 'successes': 2, 'window': 4}
    assert tracker.add(False, True)       # 2-5: no crash, 3 successes
    assert not tracker.add(True, False)   # 3-6: episode 6 crashed
    for _ in range(3):                    # 4-7, 5-8, 6-9: each holds episode 6's crash
        assert not tracker.add(False, True)
    assert tracker.add(False, True)       # 7-10: no crash, 4 successes
    assert tracker.best == {'episode': 10, 'crashes': 0, 'successes': 4, 'window': 4}
    resumed = TrainingWindowTracker()
    resumed.load_state_dict(tracker.state_dict())
    assert resumed.best == tracker.best and list(resumed.recent) == list(tracker.recent)
    assert not resumed.add(False, True)   # 8-11: the same as the best: a tie keeps the older
    assert resumed.best['episode'] == 10
