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
"""

from __future__ import annotations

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
