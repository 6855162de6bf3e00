"""How node values get their memory from the operating system.

Node values are large arrays (48 frames of 85k faces' gradients are 290 MB)
and an interactive session makes a new one at every edit. NumPy asks Linux
for transparent huge pages on large allocations (``madvise``); where the
kernel then compacts memory to find free 2 MB pages (THP ``defrag`` set to
``madvise``, Debian's default), a fresh 290 MB array took 0.5-0.7 s to
touch on the machine of the bench, against 0.17 s with ordinary pages, and
the time varied with the state of the machine's memory. A scribble change
at Elephant size went from 0.9-1.8 s to a steady 1.0-1.2 s, and cold runs
got faster too. So the engine turns the request off, unless the user chose
with NumPy's own ``NUMPY_MADVISE_HUGEPAGE`` variable.

Freed memory is kept for the next array (:func:`keep_freed_memory`). glibc's
malloc by default gives blocks from 128 kB up mappings of their own (a
threshold it raises only as it sees such blocks freed, to 32 MB at most) and
trims the heap whenever 128 kB at its top are free, so big temporaries are
fresh memory whose pages fault in one at a time. On the virtual machines of
the bench a page the system gets back from the process is soon handed back
to the host (free page reporting), and faulting it in again costs the host's
work: measured in one process, the first 2 GB of fresh arrays touched at
0.4 s a GB, the next at 3.8-8.8 s a GB. So every block comes from the heap
(no mappings of their own) and the heap is never trimmed: a process keeps
the memory it once had and reuses it. Measured there, the million size's
cold run, one run each: kernel time 55 s -> 34 s, cold run 124 s -> 105 s,
the same peak (5.9 GB); the whole million bench 126 s -> 109 s cold, peak
6.6 -> 6.8 GB. (Earlier, with blocks below 32 MB kept and the rest mapped:
the first mean-value Laplacian of a million-triangle mesh 6.9 s -> 1.0 s, the
cold run 190 s -> 145 s.) The cost is that memory freed by one edit stays
with the process for the next instead of going back to the system.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np


def prefer_small_pages() -> bool:
    """Stop NumPy from asking for huge pages, unless ``NUMPY_MADVISE_HUGEPAGE`` is set.

    Returns
    -------
    bool, whether the setting was changed (False when the user chose, or this
    NumPy has no such setting).
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    core = getattr(np, "_core", None) or np.core  # NumPy 2 renamed the module
    setter = getattr(core.multiarray, "_set_madvise_hugepage", None)
    if setter is None:
        return False
    setter(False)
    return True


# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -2, -4, -8
# No block gets a mapping of its own (mallopt's documented 0), the heap is never
# trimmed (its documented -1), and the heap grows by this margin at a time.
OWN_MAPPINGS = 0
NEVER_TRIM = -1
GROWTH_MARGIN = 64 << 20
# Arenas, the heaps threads allocate from: one per core this process may run on, so the
# pools' threads (one per core) rarely share a lock. A thread's arena is made of 64 MB
# mappings that glibc unmaps once they are empty, so fewer arenas fault in less; one
# arena for all threads faults least but makes them wait for each other. Measured
# (Elephant scribble change, median of 12, two runs; the million's mapped gradients'
# page faults): one arena 0.60, 0.53 s, 44k; one per core 0.37, 0.37 s, 323k; glibc's
# default (eight per core) 0.38, 0.46 s, 408k.
ARENAS_PER_CORE = 1
# Set by the user, these variables choose malloc's behaviour themselves.
MALLOC_VARIABLES = ("MALLOC_ARENA_MAX", "MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_",
                    "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "GLIBC_TUNABLES")


def keep_freed_memory() -> bool:
    """Have glibc's malloc keep freed blocks for reuse instead of returning them at once.

    See the module docstring. Nothing changes where the user set one of
    :data:`MALLOC_VARIABLES`, or where the C library is not glibc.

    Returns
    -------
    bool, whether the settings were changed.
    """
    if any(name in os.environ for name in MALLOC_VARIABLES):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # no C library to load, or not glibc's interface
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    settings = ((_M_MMAP_MAX, OWN_MAPPINGS), (_M_TRIM_THRESHOLD, NEVER_TRIM),
                (_M_TOP_PAD, GROWTH_MARGIN), (_M_ARENA_MAX, ARENAS_PER_CORE * (cores or 1)))
    return all([mallopt(option, value) == 1 for option, value in settings])
