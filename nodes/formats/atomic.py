"""Writing files so that readers never see a partial one.

Every writer in this package writes into a hidden temporary file next to its
destination and renames it over the destination with :func:`os.replace` only
when everything was written; on any exception the temporary file is removed
and the destination is left as it was. The temporary file lives in the same
folder because a rename is atomic only within one file system.
"""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from animsynth.nodes.formats.common import PathLike


@contextmanager
def atomic_write(path: PathLike) -> Iterator[BinaryIO]:
    """Open a binary file that appears at ``path`` only if the ``with`` block succeeds.

    The destination's folder is created if needed.

    Parameters
    ----------
    path : the destination file

    Yields
    ------
    a binary file object open for writing
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    # os.open with mode 0o666 lets the umask decide the permissions, as a plain open() would.
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(descriptor, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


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
    staging = Path(tempfile.mkdtemp(dir=destination, prefix=".animsynth-staging-"))
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)
