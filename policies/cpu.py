# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Process-wide CPU settings.

Process-wide CPU settings, applied once by every entry point that trains or decides
(`train`, `evaluate`, `trainer_node`, `policy_node`, the benchmarks).

    configure_cpu(threads=1)

What it sets, and why (measurements in bench/RESULTS.md):
- torch's intra-op threads: the nets are small, and with two training runs on a 2-core machine
  more threads than cores only makes them preempt each other.
- denormal floats flushed to zero: Adam's moment estimates of weights whose gradient is zero
  (ReLU units that never fire) decay geometrically into the denormal range (< 1.2e-38), where
  every float op on them costs tens of times more. Flushing changes only values below 1.2e-38.
- glibc's allocator told to keep freed memory: by default it returns large freed blocks to the
  OS and maps fresh pages for the next large tensor, so an update page-faults on the few
  hundred activation tensors it allocates, every time. Raising the mmap and trim thresholds
  keeps those blocks for reuse (a no-op where the C library is not glibc).
"""

import ctypes
import ctypes.util

import torch

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_KEEP_BYTES = 256 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds; True where that took effect."""
    name = ctypes.util.find_library('c')
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    # the mmap threshold is capped at 32 MiB on 64-bit glibc (HEAP_MAX / 2)
    return bool(mallopt(_M_MMAP_THRESHOLD, 32 * 1024 * 1024)) and \
        bool(mallopt(_M_TRIM_THRESHOLD, _KEEP_BYTES))


def configure_cpu(threads: int = 1) -> None:
    if threads < 1:
        raise ValueError(f'threads must be >= 1, got {threads}')
    torch.set_num_threads(threads)
    flush_denormals()
    keep_freed_memory()


def flush_denormals() -> None:
    """
    Flush denormals in the calling thread.

    The flag lives in each thread's floating-point control register, so a thread that trains
    (trainer_node's learner) must set it itself.
    """
    torch.set_flush_denormal(True)
