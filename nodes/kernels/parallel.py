"""Work shared out over the cores: forked processes for a movie's frames, threads for
numpy's and scipy's array work.

:func:`threaded_blocks` runs blocks of array work on a few threads. numpy's
loops and scipy's sparse products release the GIL, so two blocks of a
blend or two frames' right-hand sides run at once; the Python between
their calls is small against them.

open3d's ``RaycastingScene.cast_rays`` holds the GIL (its Python binding
releases nothing) and casts on one thread, so threads cannot draw two frames
at once; processes can. :func:`forked_map` forks them, so the work (meshes,
cameras, colours) reaches them without pickling, and they write their results
into one anonymous shared mapping, so nothing is pickled back either.

No failure of a child can hang or break the call. The parent draws its own
share, then every item no child has finished, from the last one back; when
all are done it kills the children (one may still be drawing an item the
parent has drawn too) and reaps them, so none outlives the call. A child that
could not be forked, crashed, raised or deadlocked (forking a process with
threads can leave a lock held forever in the child) only means that the
parent does its share: an error is then raised by the parent, with its own
traceback. Items must therefore be deterministic: a child and the parent may
both write the same item, and must write the same bytes.
"""

from __future__ import annotations

import mmap
import os
import signal
import sys
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np


def available_cores() -> int:
    """Processors this process may run on (its affinity, where the system tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def threaded_blocks(work: Callable[[slice], None], count: int, step: int) -> None:
    """``work(block)`` for consecutive slices of ``step`` items covering range(count),
    on one thread per core.

    ``work`` must write its results itself, each block to places no other
    block touches; an error in any block is raised here, after all have ended.

    Parameters
    ----------
    work : callable(slice) -> None
    count : int, items
    step : int, items per block, at least 1
    """
    blocks = [slice(first, first + step) for first in range(0, count, max(step, 1))]
    if len(blocks) <= 1 or available_cores() == 1:
        for block in blocks:
            work(block)
        return
    with ThreadPoolExecutor(min(available_cores(), len(blocks))) as pool:
        for future in [pool.submit(work, block) for block in blocks]:
            future.result()


def can_fork() -> bool:
    """Whether :func:`forked_map` forks here: on Linux only, where fork is the
    default start of processes (macOS's system libraries are not fork-safe)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def forked_map(function: Callable[[int], np.ndarray], count: int, shape: tuple[int, ...],
               dtype: np.dtype, workers: int) -> np.ndarray:
    """``function(i)`` for every i in range(count), shared out over forked processes.

    Process p of the ``workers`` (the parent is process 0) takes items p,
    p + workers, ...; the parent then takes every item still undone, last
    first, and kills and reaps the children (see the module docstring).

    Parameters
    ----------
    function : callable, i -> array of ``shape`` and ``dtype``; deterministic
    count : int, items
    shape : tuple of int, the shape of one result
    dtype : numpy dtype of the results
    workers : int, processes including this one; 1 (or no fork) computes here only

    Returns
    -------
    (count, *shape) array of ``dtype``; with more than one process, a view of
    shared memory that lives as long as the array
    """
    processes = min(workers, count) if can_fork() else 1
    if processes <= 1:
        out = np.empty((count, *shape), dtype=dtype)
        for i in range(count):
            out[i] = function(i)
        return out
    size = count * int(np.prod(shape)) * np.dtype(dtype).itemsize
    shared = mmap.mmap(-1, size + count)  # anonymous and shared: children write, the parent reads
    out = np.frombuffer(shared, dtype=dtype, count=count * int(np.prod(shape))).reshape(count, *shape)
    done = np.frombuffer(shared, dtype=np.uint8, count=count, offset=size)
    children = []
    try:
        for p in range(1, processes):
            try:
                with warnings.catch_warnings():
                    # Python 3.12 warns when a process with threads forks: the parent's
                    # taking back of undone items makes a deadlocked child harmless.
                    warnings.simplefilter("ignore", DeprecationWarning)
                    pid = os.fork()
            except OSError:
                break  # no more processes to be had: the parent does their share
            if pid == 0:
                _child(function, range(p, count, processes), out, done)
            children.append(pid)
        for i in [*range(0, count, processes), *range(count - 1, -1, -1)]:
            if not done[i]:
                out[i] = function(i)
                done[i] = 1
    finally:
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)  # a zombie's pid stays its own until reaped
                os.waitpid(pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass  # reaped already, where SIGCHLD is ignored
    return out


def _child(function: Callable[[int], np.ndarray], items: range, out: np.ndarray,
           done: np.ndarray) -> None:
    """A forked child's whole life: its items, then ``os._exit`` (never returning into
    the parent's code, nor running its exit handlers or flushing its buffers)."""
    status = 1
    try:
        for i in items:
            out[i] = function(i)
            done[i] = 1
        status = 0
    except BaseException:  # the parent redoes the item and raises the error itself
        pass
    finally:
        os._exit(status)
