# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Command-line entry points: a user's mistake is one line naming the problem, not a traceback.

    @one_line_errors('train')
    def main(argv=None) -> int: ...

ValueError and OSError (a bad checkpoint, a missing file, a value out of range) print
'<prog>: <what is wrong>' and exit 2; anything else is a bug and keeps its traceback.
"""

import functools
import signal
import sys


def one_line_errors(prog: str):
    def wrap(main):
        @functools.wraps(main)
        def guarded(argv=None) -> int:
            try:
                return main(argv)
            except (ValueError, OSError) as error:
                text = str(error)
                print(text if text.startswith(f'{prog}: ') else f'{prog}: {text}',
                      file=sys.stderr)
                return 2
        return guarded
    return wrap


class StopRequest:
    """
    Stop a run at the end of an episode on SIGINT or SIGTERM.

    SIGINT (Ctrl-C) or SIGTERM asks the run to stop at the end of the current episode,
    where its resume state can be saved exactly; a second signal stops it at once.
    """

    def __init__(self):
        self.requested = False
        self.previous = {sig: signal.signal(sig, self._handle)
                         for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print('train: stopping at the end of this episode (resume state will be saved; '
              'signal again to stop now)', file=sys.stderr, flush=True)

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
