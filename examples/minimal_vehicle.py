# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A minimal vehicle for ua2mdc_ros: copy it and put your vehicle where `Cart` is.

A cart on a rail (observation [position, velocity], one command: a force in [-2, 2]) that
should stop at 0. It speaks the whole contract of the README's "Your own vehicle" (which shows
how to run it beside a policy and a trainer of its sizes): observation, transition with seq,
episode events declaring its sizes, one step per command, pacing on the trainer's `learned`,
and validation: on the trainer's signed request it flies the validation episodes (seeded, no
transitions), marked in its events, and goes back to training. After its last training
episode (marked "last") it awaits the trainer's word: a validation due there, or stop.
`choose_policy --vehicle /cart` asks for the selection episodes the same way.
"""

import json
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sim_bridge.bridge import TrainerPacing
from sim_bridge.episode_seeds import validation_episodes
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout, String, UInt64
from ua2mdc_ros.ros.node_helpers import wait_until_delivered
from ua2mdc_ros.wire.interface import InterfaceError
from ua2mdc_ros.wire.validation_request import RequestGate
from ua2mdc_ros.wire.weights_auth import load_or_create_key

MAX_UNLEARNED = 4        # hold the next observation while more await the trainer
HOLD_TIMEOUT_S = 10.0    # a trainer silent this long is given up on: step on at full rate
UNANSWERED_S = 1.0       # an observation unanswered this long is sent again (a new policy)
WORD_TIMEOUT_S = 60.0    # after the last episode: a trainer silent this long is given up on


class Cart:
    """Your vehicle: reset() -> observation; step(command) -> (observation, reward, done)."""

    def reset(self, rng):
        self.x, self.v, self.t = rng.uniform(-1, 1), 0.0, 0
        return [self.x, self.v]

    def step(self, force):
        self.v += 0.1 * float(np.clip(force[0], -2, 2))
        self.x += 0.1 * self.v
        self.t += 1
        return [self.x, self.v], -(self.x ** 2 + 0.1 * self.v ** 2), self.t >= 50

    def at_rest(self):
        """Whether it has stopped at 0: the success a selection counts (README)."""
        return abs(self.x) < 0.1 and abs(self.v) < 0.1


def segments(*named):
    """Return a Float32MultiArray whose layout names each segment (label, size, stride = size)."""
    dims = [MultiArrayDimension(label=k, size=len(v), stride=len(v)) for k, v in named]
    return Float32MultiArray(layout=MultiArrayLayout(dim=dims),
                             data=[float(x) for _, v in named for x in v])


class VehicleNode(Node):
    def __init__(self):
        super().__init__('minimal_vehicle')
        self.episodes = self.declare_parameter('episodes', 10).value
        # training: begin only once a trainer has reported (as sim_bridge's wait_for_trainer)
        self.wait_for_trainer = self.declare_parameter('wait_for_trainer', False).value
        reliable = QoSProfile(depth=1)  # deep queues for transitions and events: each counts
        self.obs_pub = self.create_publisher(Float32MultiArray, 'observation', reliable)
        self.transition_pub = self.create_publisher(Float32MultiArray, 'transition', 2000)
        self.episode_pub = self.create_publisher(String, 'episode', 100)
        self.create_subscription(Float32MultiArray, 'command', self.on_command, reliable)
        self.create_subscription(UInt64, 'learned', self.on_learned, reliable)
        # the trainer's requests, signed with the weights key (the trainer's file, copied here)
        self.requests = RequestGate(load_or_create_key()[0])
        self.create_subscription(String, 'validation', self.on_request, 10)
        self.validation = None      # the validation being flown (or due): its episodes, ...
        self.cart, self.rng = Cart(), np.random.default_rng(0)
        # what was sent and learned; it counts what never reached the trainer as learned
        self.pacing = TrainerPacing(MAX_UNLEARNED)
        self.episode, self.held_since, self.done = 0, None, False
        self.awaiting_since = None  # its last episode flown: awaiting the trainer's word
        self.stop_asked = False     # the trainer asked it to stop after this episode
        self.began = False          # its first episode (a validation one, when asked first)
        self.create_timer(0.5, self.start)         # until a policy listens
        self.create_timer(0.1, self.while_held)
        self.create_timer(0.1, self.while_unanswered)
        self.sent_at = None         # when the observation awaiting a command went out
        self.get_logger().info(f'waiting for a policy on {self.obs_pub.topic_name}')

    def start(self):
        # a policy listens, and every reader on the graph (a trainer's) has matched our writers,
        # so what we send first is not lost to discovery
        matched = all(pub.get_subscription_count() >= self.count_subscribers(pub.topic_name)
                      for pub in (self.obs_pub, self.transition_pub, self.episode_pub))
        # a trainer has reported on `learned`, so pacing counts from our first step (a later
        # first report counts all sent before it as learned); with wait_for_trainer false, no
        # trainer yet discovered is none at all (discovery can find the policy first)
        trainer_ready = self.pacing.reported is not None or not self.wait_for_trainer and \
            self.count_publishers(self.resolve_topic_name('learned')) == 0
        if not self.began and self.obs_pub.get_subscription_count() > 0 and matched and \
                trainer_ready:
            self.began = True
            self.begin_episode()
            self.send_observation()

    def begin_episode(self):
        sizes = {'observation_size': 2, 'action_low': [-2.0], 'action_high': [2.0],
                 'can_validate': True}   # what it declares: a trainer checks the sizes
        if self.validation is not None:  # a validation episode: its own seed, its own rng
            v = self.validation
            scenario, seed = v['plan'][v['index']]
            self.ret, self.obs = 0.0, self.cart.reset(np.random.default_rng(seed))
            v['fields'] = {'validation': v['id'], 'validation_episode': v['index'],
                           'validation_episodes': len(v['plan']), 'scenario': scenario,
                           'seed': seed, 'weights_version': v['weights_version']}
            self.event('start', episode=self.episode, **v['fields'], **sizes)
            return
        self.episode += 1
        self.ret, self.obs = 0.0, self.cart.reset(self.rng)
        self.event('start', episode=self.episode, **sizes)

    def on_request(self, msg):
        try:
            request = self.requests.accept(msg.data)   # signed, and newer than the last
        except InterfaceError as error:
            self.get_logger().warn(f'refused a request: {error}')
            return
        if request['request'] == 'stop':
            self.stop_asked = True                     # finish after this episode
        elif self.validation is None:                  # flown after this episode
            self.validation = {'id': request['id'], 'index': 0,
                               'plan': validation_episodes(request['episodes'], request['seed']),
                               'weights_version': request['weights_version']}
        if self.awaiting_since is not None:            # the word after the last episode
            self.awaiting_since = None
            if request['request'] == 'stop':
                self.finish()
            else:
                self.begin_episode()
                self.send_observation()

    def event(self, kind, **fields):
        self.episode_pub.publish(String(data=json.dumps({'event': kind, **fields})))

    def on_command(self, msg):
        if self.done or not self.began or self.held_since is not None or \
                self.awaiting_since is not None:
            return
        command = list(msg.data)
        self.sent_at = None
        next_obs, reward, truncated = self.cart.step(command)
        self.ret += reward
        validating = self.validation is not None and 'fields' in self.validation
        if not validating:   # a validation episode's steps are no training data
            self.transition_pub.publish(segments(
                ('obs', self.obs), ('action', command), ('reward', [reward]),
                ('next_obs', next_obs), ('terminated', [0.0]), ('truncated', [float(truncated)]),
                ('seq', [self.pacing.sent % (1 << 24)])))
            self.pacing.on_sent()
        self.obs = next_obs
        end = {'episode': self.episode, 'outcome': 'timed_out', 'success': self.cart.at_rest(),
               'steps': self.cart.t, 'return': self.ret}
        if truncated and validating:
            v = self.validation
            self.event('end', **end, **v['fields'])
            v['index'] += 1
            if v['index'] == len(v['plan']):
                self.get_logger().info(f"validation {v['id']} flown")
                self.validation = None
            else:
                del v['fields']
            if self.stop_asked or self.validation is None and self.episode >= self.episodes:
                return self.finish()
            self.begin_episode()
        elif truncated:
            # the last one, unless a validation is due: a trainer may ask for one there
            last = self.episode >= self.episodes and self.validation is None and \
                not self.stop_asked and self.trainer_may_ask()
            self.event('end', **end, **({'last': True} if last else {}))
            self.get_logger().info(f'episode {self.episode}: return {self.ret:.1f}, '
                                   f'{self.cart.t} steps, {self.pacing.sent} transitions sent')
            if last:
                self.awaiting_since = time.monotonic()   # on_request takes the word
                return
            if self.stop_asked or self.episode >= self.episodes and self.validation is None:
                return self.finish()
            self.begin_episode()
        if self.pacing.behind():
            self.held_since = time.monotonic()
        else:
            self.send_observation()

    def on_learned(self, msg):
        self.pacing.on_learned(msg.data)
        if self.held_since is not None and not self.pacing.behind():
            self.step_on()

    def trainer_may_ask(self):
        """Whether a trainer (or choose_policy) may ask for a validation: one writes requests."""
        return self.count_publishers(self.resolve_topic_name('validation')) > 0

    def finish(self):
        self.done = True
        self.event('stop')     # finished: a monitor or recorder waiting stops too

    def while_held(self):
        if self.awaiting_since is not None:   # held for the trainer's word, as for pacing
            waited_s = time.monotonic() - self.awaiting_since
            self.event('hold', held_s=round(waited_s, 3))
            if waited_s > WORD_TIMEOUT_S:
                self.get_logger().warn('no word from the trainer after the last episode: done')
                self.finish()
            elif not self.trainer_may_ask():
                self.finish()   # the trainer is gone
            return
        if self.held_since is None:
            return
        held_s = time.monotonic() - self.held_since
        self.event('hold', held_s=round(held_s, 3))    # so the policy stands by, no fallback
        if held_s > HOLD_TIMEOUT_S:
            self.get_logger().warn(f'the trainer has been silent for {HOLD_TIMEOUT_S:g} s: '
                                   'stepping on without it')
            self.pacing.give_up_waiting()
            self.step_on()

    def while_unanswered(self):
        # a policy that restarts (or another that takes over) never saw our last observation
        if self.sent_at is not None and time.monotonic() - self.sent_at > UNANSWERED_S:
            self.send_observation()

    def send_observation(self):
        self.sent_at = time.monotonic()
        self.obs_pub.publish(segments(('observation', self.obs)))

    def step_on(self):
        self.held_since = None
        self.send_observation()


def main():
    rclpy.init()
    node = VehicleNode()
    while rclpy.ok() and not node.done:
        rclpy.spin_once(node, timeout_sec=0.1)
    if rclpy.ok():   # finished: the last transitions and events reach a busy trainer
        wait_until_delivered(node, 3.0)
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
