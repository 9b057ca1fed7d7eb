# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Process-wide CPU settings.

Process-wide CPU settings, applied once by every entry point that trains or decides
(`train`, `evaluate`, `trainer_node`, `policy_node`, the benchmarks).

    configure_cpu(threads=1)
    precision, why = resolve_precision('auto')   # 'bf16' where the CPU has native bf16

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
    import torch   # here, not above: the ROS nodes read PRECISIONS without loading torch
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
    import torch
    torch.set_flush_denormal(True)


# Training precision. 'bf16' runs the networks' matmuls of an update in bfloat16 (torch.autocast);
# weights, optimiser state, target updates, losses and decisions stay float32.
PRECISIONS = ('auto', 'fp32', 'bf16')
# what makes bf16 matmuls fast: AVX512-BF16's dot products, or AMX's tiles (Intel). Without
# them torch converts to float32 and back, which is slower than float32 alone (bench/RESULTS.md)
NATIVE_BF16_FLAGS = ('avx512_bf16', 'amx_bf16')


def cpu_flags() -> set:
    """Return the instruction-set flags of this machine's CPU (empty where /proc has none)."""
    try:
        text = open('/proc/cpuinfo').read()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith('flags'):
            return set(line.partition(':')[2].split())
    return set()


def resolve_precision(requested: str, flags: set = None) -> tuple:
    """
    Return (precision, why): 'fp32' or 'bf16' for `requested`, and the reason, to say at start.

    'auto' is bf16 only where the CPU has native bf16 (NATIVE_BF16_FLAGS, read from the CPU's
    flags, never guessed from its vendor), fp32 elsewhere. An explicit choice is kept, with a
    word when bf16 is asked for on a CPU that would emulate it.
    """
    if requested not in PRECISIONS:
        raise ValueError(f'precision must be one of {", ".join(PRECISIONS)}, got {requested!r}')
    flags = cpu_flags() if flags is None else flags
    native = sorted(flags & set(NATIVE_BF16_FLAGS))
    if requested == 'fp32':
        return 'fp32', 'asked for'
    if requested == 'bf16':
        return 'bf16', ('asked for; this CPU has ' + ' and '.join(native) if native else
                        'asked for; this CPU has no native bf16 (no avx512_bf16 or amx_bf16): '
                        'slower than fp32 here')
    if native:
        return 'bf16', 'auto: this CPU has ' + ' and '.join(native)
    return 'fp32', 'auto: this CPU has no native bf16 (no avx512_bf16 or amx_bf16)'


def run_precision(requested: str, resumed_in: str = None, option: str = '--precision ') -> tuple:
    """
    Return (precision, why) for a training run; `resumed_in`: the precision a resumed run had.

    A fresh run: resolve_precision. A resumed run keeps its own, whatever this CPU has (it can
    change between a stop and its resume); asking for another is refused (ValueError, naming
    `option`), so a run never switches precision half-way.
    """
    if resumed_in is None:
        return resolve_precision(requested)
    if requested not in ('auto', resumed_in):
        raise ValueError(f'the run trains in {resumed_in}; resume it with {option}{resumed_in} '
                         '(or auto)')
    return resumed_in, "the resumed run's own"
