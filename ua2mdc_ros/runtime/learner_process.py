# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The trainer's learner in a process of its own, so that updates never wait on the ROS thread.

With the learner as a thread of the trainer node, every wake-up of the ROS thread took the
interpreter lock from it (py-spy: the ROS thread held it in 54 % of the lock's samples), and
training through ROS ran at 0.83x the speed of training in-process. Here the trainer node keeps
the intake (ua2mdc_ros.runtime.vehicle_intake) and a `Learner` (ua2mdc_ros.runtime.learner)
runs in a process of its own, with its own interpreter lock and core.

The link is two multiprocessing queues (each with a feeder thread, so a put never blocks):
- to the learner: ('transitions', [Transition, ...]) in the order they arrived, ('forget',
  [store index, ...]) of transitions it must take back, ('episode', crashed, success, vehicle,
  last) of each training episode's end (best.pt; vehicle: the one that ended it if it can fly
  validation episodes, else None; last: its last, after which it awaits a word),
  ('validated', id, validation or None) when a validation is scored (or void), and ('stop',);
- from it: ('log', level, text) at any time, ('ready', facts) or ('failed', why) once, then
  ('learned', count) whenever that count changes, ('weights', layout, payload, version, ms)
  when due, ('validate', id, episodes, weights version, training episode, vehicle) when a
  validation is due (its weights shipped just before; none after it till it is scored),
  ('released', vehicle) when a vehicle's last episode calls for none (it may stop),
  ('validation', row, validation, safe in a row, safe enough) once scored, ('status', stats,
  metrics, counters) every STATUS_EVERY_S, and ('stopped', failure) last (failure: None when
  the final checkpoint was written, else why not).
The learner stops on ('stop',), on SIGINT or SIGTERM (a terminal's Ctrl-C reaches the whole
process group) or when the trainer node's process is gone: it finishes its update, writes its
final checkpoint and ends. A second signal is ignored, so it never cuts that write short.
"""

from collections import deque
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from typing import Callable, List, Optional, Sequence

from ua2mdc_ros.runtime.learner import open_learner
from ua2mdc_ros.runtime.learner_settings import LearnerSettings

STATUS_EVERY_S = 0.5    # statistics and progress.json
IDLE_WAIT_S = 0.05      # how long the learner waits for transitions when it owes no update
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class LearnerService:
    """The learner process's loop: store what arrives, pay owed updates, ship, checkpoint."""

    def __init__(self, learner, settings: LearnerSettings, inbox, outbox,
                 signalled: threading.Event):
        self.learner, self.settings = learner, settings
        self.inbox, self.outbox = inbox, outbox
        self.signalled = signalled     # SIGINT or SIGTERM came (a second changes nothing)
        self.stop_asked = False
        self.errors = 0
        self.last_published = self.last_checkpoint = learner.agent.num_updates
        self.checkpoint_at = time.monotonic() + settings.checkpoint_every_s
        self.status_at = 0.0
        self.reported_learned = None
        # time spent waiting for transitions with no update owed: near 0 while the learner is
        # what limits training, large while it waits for vehicles
        self.idle_s = 0.0
        self.idle_since = (time.monotonic(), 0.0)   # (time, idle_s) at the last status

    def run(self) -> None:
        started = time.monotonic()
        self.learner.agent.warm_up()   # now, not at the first update: a stop would wait on it
        self.outbox.put(('log', 'info', f'ready to learn ({time.monotonic() - started:.1f} s to '
                                        'warm up)'))
        self.outbox.put(('learning',))
        self.publish_weights()
        while not (self.stop_asked or self.signalled.is_set()):
            owing = self.learner.owed >= 1.0
            for message in self.receive(0.0 if owing else IDLE_WAIT_S):
                if message[0] == 'stop':
                    self.stop_asked = True
                elif message[0] == 'forget':
                    self.learner.forget(message[1])
                elif message[0] == 'episode':
                    self.end_episode(*message[1:])
                elif message[0] == 'validated':
                    self.finish_validation(*message[1:])
                else:
                    self.learner.store(message[1])
            if self.stop_asked or self.signalled.is_set():
                break
            try:
                self.learner.run_owed_updates(1)
                self.ship_and_keep()
            except Exception as error:  # noqa: B902 -- the learner must not die silently
                self.errors += 1
                self.outbox.put(('log', 'update_error', f'{type(error).__name__}: {error}'))
                time.sleep(1.0)
            self.report()
        failure = self.learner.checkpoint(final=True)   # and progress.json says: clean
        self.report(final=True)
        self.outbox.put(('stopped', failure))

    def receive(self, wait: float) -> List[tuple]:
        """Return every message waiting (after waiting up to `wait` s for a first one)."""
        messages = []
        try:
            if wait > 0:
                started = time.monotonic()
                try:
                    messages.append(self.inbox.get(timeout=wait))
                finally:
                    self.idle_s += time.monotonic() - started
            while True:
                messages.append(self.inbox.get_nowait())
        except queue.Empty:
            return messages

    def ship_and_keep(self) -> None:
        """Ship weights and write checkpoints when due."""
        updates = self.learner.agent.num_updates
        if updates - self.last_published >= self.settings.publish_every_updates and \
                not self.learner.holds_weights:
            self.publish_weights()
        due = updates - self.last_checkpoint >= self.settings.checkpoint_every_updates or \
            (time.monotonic() >= self.checkpoint_at and updates > self.last_checkpoint)
        if due:
            failure = self.learner.checkpoint()
            self.last_checkpoint = updates
            self.checkpoint_at = time.monotonic() + self.settings.checkpoint_every_s
            if failure is not None:
                self.outbox.put(('log', 'checkpoint_error', failure))

    def end_episode(self, crashed: bool, success: bool, vehicle=None, last=False) -> None:
        """Take a training episode's outcome in: best.pt by its window; a validation if due."""
        try:
            best = self.learner.end_episode(crashed, success)
        except (ValueError, OSError) as error:
            self.file_failed('best.pt', error)
            best = None
        if best is not None and self.learner.checkpoint_dir is not None:
            self.outbox.put(('log', 'info', f"best.pt: the {best['window']} training episodes "
                             f"ending at episode {best['episode']}, {best['crashes']} crashes, "
                             f"{best['successes']} successes"))
        skipped, cut_short = self.learner.validations_skipped, self.learner.cut_short
        if not self.learner.validation_due(vehicle is not None):
            if cut_short is not None:
                self.outbox.put(('log', 'warn', 'the validation after training episode '
                                 f'{cut_short.training_episode} that a stop cut short is given '
                                 'up: this vehicle cannot fly validation episodes'))
                self.publish_weights()
            elif self.learner.validations_skipped > skipped:
                self.outbox.put(('log', 'info', 'a validation fell due while one is flown: '
                                                'skipped'))
            if last and vehicle is not None:
                self.outbox.put(('released', vehicle))
            return
        started = time.monotonic()
        request_id, episodes, training_episode, (layout, payload) = \
            self.learner.begin_validation(self.settings.key)
        version = self.learner.under_test.version
        if cut_short is None:   # (one asked again flies the weights shipped, latched, at start)
            self.last_published = self.learner.agent.num_updates
            self.outbox.put(('weights', layout, payload, version,
                             (time.monotonic() - started) * 1e3))
        self.outbox.put(('validate', request_id, episodes, version, training_episode, vehicle))

    def finish_validation(self, request_id: int, result) -> None:
        """Take a validation's score (None: void); ship again."""
        learner = self.learner
        try:
            row = learner.finish_validation(request_id, result)
        except (ValueError, OSError) as error:
            self.file_failed('validation', error)
            row = None
        if row is not None:
            self.outbox.put(('validation', row, learner.last_validation.to_dict(),
                             learner.validation.safe_in_a_row,
                             self.settings.until_safe and learner.validation.safe_enough))
        self.publish_weights()   # what was learned meanwhile

    def file_failed(self, what: str, error: Exception) -> None:
        self.learner.checkpoint_failures += 1    # counted as latest.pt's failures are
        self.outbox.put(('log', 'checkpoint_error', f'{what}: {type(error).__name__}: '
                                                    f'{error}'[:200]))

    def publish_weights(self) -> None:
        started = time.monotonic()
        weights = self.learner.weights_to_ship()
        layout, payload = self.learner.sign(self.settings.key, weights)
        self.last_published = self.learner.agent.num_updates
        self.outbox.put(('weights', layout, payload, weights.version,
                         (time.monotonic() - started) * 1e3))

    def report(self, final: bool = False) -> None:
        """
        Say what was learned when it changes; statistics and progress every STATUS_EVERY_S.

        final: the last statistics, after the final checkpoint (which wrote the progress).
        """
        learner = self.learner
        if learner.learned != self.reported_learned:
            self.reported_learned = learner.learned
            self.outbox.put(('learned', learner.learned))
        now = time.monotonic()
        if not final and now < self.status_at:
            return
        self.status_at = now + STATUS_EVERY_S
        since, idle_then = self.idle_since
        self.idle_since = (now, self.idle_s)
        idle_fraction = (self.idle_s - idle_then) / (now - since) if now > since else 0.0
        try:
            if not final:
                learner.write_progress()   # nothing without a checkpoint_dir
        except OSError:
            pass   # a full disk: the next checkpoint's failure is counted and says so
        self.outbox.put(('status', {**learner.stats(), 'learner_idle_fraction': idle_fraction},
                         dict(learner.last_metrics),
                         {'learner_errors': self.errors,
                          'checkpoint_failures': learner.checkpoint_failures,
                          'stored_here': learner.stored_here}))
        parent = multiprocessing.parent_process()
        if parent is not None and not parent.is_alive():
            self.stop_asked = True     # the node is gone: keep what was learned, and end


def serve(settings: LearnerSettings, inbox, outbox) -> None:
    """Run the learner process (the target of LearnerProcess)."""
    signalled = threading.Event()
    for signum in STOP_SIGNALS:
        signal.signal(signum, lambda signum, frame: signalled.set())
    # the node blocked the stop signals while it started this process: now they are handled
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    from policies.cpu import configure_cpu
    configure_cpu(1)
    try:
        learner, facts = open_learner(settings, lambda level, text: outbox.put(('log', level,
                                                                               text)))
    except (ValueError, OSError) as error:
        outbox.put(('failed', str(error)))
        end(outbox)
    outbox.put(('ready', facts))
    LearnerService(learner, settings, inbox, outbox, signalled).run()
    end(outbox)


def end(outbox) -> None:
    """
    End the learner process once what it said has reached the node.

    Its files are written and closed by now; the interpreter's own exit (freeing torch, a
    full garbage collection: seconds, measured by bench/shutdown.py) would only delay the
    node's stop, so it is skipped.
    """
    parent = multiprocessing.parent_process()
    if parent is not None and parent.is_alive():
        outbox.close()
        outbox.join_thread()   # the node reads until 'stopped': this returns
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


# -- the trainer node's side -----------------------------------------------------------------
class LearnerProcess:
    """
    The learner process, seen from the trainer node.

    A reader thread takes in what the learner says and calls on_news() (the node triggers a
    guard condition, so that its ROS thread handles it); `learned`, `status`, `weights` and
    `logs` hold what it said.
    """

    def __init__(self, settings: LearnerSettings, on_news: Callable[[], None],
                 log: Callable[[str, str], None]):
        context = multiprocessing.get_context('spawn')   # never fork a process with DDS threads
        self.inbox, self.outbox = context.Queue(), context.Queue()
        self.process = context.Process(target=serve, args=(settings, self.inbox, self.outbox),
                                       name='learner', daemon=True)
        # a stop signal while the learner starts reaches it once it can handle it
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            self.process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        self.on_news = on_news
        self.learned = 0
        self.status: Optional[tuple] = None    # (stats, metrics, counters)
        self.weights = deque(maxlen=1)          # only the newest is worth shipping
        self.validations = deque()              # ('validate' | 'validation' | 'released', ...)
        self.logs = deque()
        self.stopped = threading.Event()
        self.learning = threading.Event()       # warmed up: from now on it has work to keep
        self.stopped_while_starting = False
        self.final_failure: Optional[str] = 'the learner process ended before its final save'
        self.exit_code: Optional[int] = None   # set when it ended without being asked
        self.stop_requested = False
        self.facts = self.wait_until_ready(log)
        self.reader = threading.Thread(target=self.read, name='learner link', daemon=True)
        self.reader.start()

    def wait_until_ready(self, log) -> dict:
        while True:
            message = self.next_message()
            if message is None:
                raise ValueError(f'the learner process ended while starting (exit code '
                                 f'{self.process.exitcode})')
            if message[0] == 'log':
                log(*message[1:])
            elif message[0] == 'failed':
                self.process.join()
                raise ValueError(message[1])
            elif message[0] == 'ready':
                return message[1]

    def next_message(self) -> Optional[tuple]:
        """Return the learner's next message, or None once it has ended."""
        while True:
            try:
                return self.outbox.get(timeout=0.5)
            except queue.Empty:
                if not self.process.is_alive():
                    return None
            except (EOFError, OSError):
                return None

    def read(self) -> None:
        """Run the reader thread."""
        while True:
            message = self.next_message()
            if message is None:
                self.process.join(1.0)
                self.exit_code = self.process.exitcode if self.process.exitcode is not None \
                    else -1
                self.stopped.set()
            elif message[0] == 'learned':
                self.learned = message[1]
            elif message[0] == 'status':
                self.status = message[1:]
            elif message[0] == 'weights':
                self.weights.append(message[1:])
            elif message[0] == 'log':
                self.logs.append(message[1:])
            elif message[0] == 'learning':
                self.learning.set()
            elif message[0] in ('validate', 'validation', 'released'):
                self.validations.append(message)
            elif message[0] == 'stopped':
                self.final_failure = message[1]
                if not self.stop_requested:
                    self.exit_code = 0     # a signal to the learner alone: it saved and ended
                self.stopped.set()
            try:
                self.on_news()
            except Exception:  # noqa: B902 -- the node is going: nobody to tell
                pass
            if self.stopped.is_set():
                return

    def send(self, transitions: list, forgotten: Sequence[int] = ()) -> None:
        """
        Hand transitions to the learner, in order (never blocks).

        forgotten: store indices of transitions handed before that the learner takes back
        (a vehicle refused after it was vetted); they follow what was handed before them.
        """
        if transitions:
            self.inbox.put(('transitions', transitions))
        if forgotten:
            self.inbox.put(('forget', list(forgotten)))

    def end_episode(self, crashed: bool, success: bool, vehicle: Optional[str] = None,
                    last: bool = False) -> None:
        """
        Tell the learner a training episode ended (never blocks).

        For best.pt, and a validation when one is due: vehicle, the one that ended it if it
        can fly validation episodes (else None). last: the vehicle's last, after which it
        awaits a validation request or ('released') a stop.
        """
        self.inbox.put(('episode', bool(crashed), bool(success), vehicle, bool(last)))

    def finish_validation(self, request_id: int, validation: Optional[dict]) -> None:
        """Hand the learner a validation's score (Validation.to_dict; None: void)."""
        self.inbox.put(('validated', int(request_id), validation))

    def stop(self, timeout: float = 120.0) -> Optional[str]:
        """
        Ask the learner for its final checkpoint and wait for it to end.

        -> None once the checkpoint is written (or there was nothing to write: still warming
        up, stopped_while_starting), else why it is not (the learner had ended, or took longer
        than `timeout`: it is then killed).
        """
        self.stop_requested = True
        if not self.learning.is_set() and self.process.is_alive():
            # still warming up: nothing learned yet, what it holds is what it loaded (a stop
            # would wait seconds for the warm-up). What it was handed meanwhile is not stored
            self.process.kill()
            self.process.join(10.0)
            self.inbox.cancel_join_thread()
            self.stopped_while_starting = True
            return None
        if self.process.is_alive():
            self.inbox.put(('stop',))
        if not self.stopped.wait(timeout):
            self.process.kill()
            self.final_failure = f'the learner took over {timeout:g} s to stop and was killed'
        self.process.join(timeout=10.0)
        self.inbox.cancel_join_thread()   # what it never read must not hold this process up
        return self.final_failure
