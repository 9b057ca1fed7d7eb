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
