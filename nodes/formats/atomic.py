"""Writing files so that readers never see a partial one.

Every writer in this package writes into a hidden temporary file next to its
destination and renames it over the destination with :func:`os.replace` only
when everything was written; on any exception the temporary file is removed
and the destination is left as it was. The temporary file lives in the same
folder because a rename is atomic only within one file system. Temporary
names say which process made them, and each write first removes those of
processes that were killed (:mod:`animsynth.graph.scratch`).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from animsynth.graph.scratch import atomic_write, remove_leftovers, staging_name
from animsynth.nodes.formats.common import PathLike

__all__ = ["atomic_write", "staging_folder"]


@contextmanager
def staging_folder(destination: PathLike) -> Iterator[Path]:
    """A hidden temporary folder inside ``destination`` for files written as a group.

    Files are written into it, then moved into ``destination`` by the caller;
    the folder and whatever is left in it are removed on exit, also on errors.

    Parameters
    ----------
    destination : the folder the files are meant for, created if needed

    Yields
    ------
    pathlib.Path of the staging folder
    """
    destination = Path(destination)
    destination.mkdir(parents=True, exist_ok=True)
    remove_leftovers(destination)
    staging = destination / staging_name()
    staging.mkdir()
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)
