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
threshold it raises only as it sees such blocks freed) and trims the heap
whenever 128 kB at its top are free, so big temporaries are fresh memory
whose pages fault in one at a time; on the virtual machines of the bench a
page fault is expensive. Measured there, quiet: the first mean-value
Laplacian of a million-triangle mesh took 6.9 s, 6.8 s of it in the kernel,
against 1.0 s with the settings below; the million size's cold run went
from 190 s to 145 s (kernel time 77 s -> 56 s). Blocks from
:data:`OWN_MAPPING_FROM` up still come from and go back to the system at
once, so the largest arrays, which make the peak, do not linger: keeping
blocks up to 1 GB as well gave 138 s, but a peak of 7.7 GB instead of 6.7.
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
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
# Blocks from this size up get a mapping of their own (the largest threshold glibc's
# default would ever adapt to, fixed from the start instead of learnt).
OWN_MAPPING_FROM = 32 << 20
# Free memory kept at the top of the heap before it is handed back, and the margin
# the heap grows by: a few of the arrays below OWN_MAPPING_FROM.
KEPT_FREE = 1 << 30
GROWTH_MARGIN = 64 << 20
# Set by the user, these variables choose malloc's behaviour themselves.
MALLOC_VARIABLES = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                    "GLIBC_TUNABLES")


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
    settings = ((_M_MMAP_THRESHOLD, OWN_MAPPING_FROM), (_M_TRIM_THRESHOLD, KEPT_FREE),
                (_M_TOP_PAD, GROWTH_MARGIN))
    return all([mallopt(option, value) == 1 for option, value in settings])
