"""Writing files whole and reproducibly: temporary names, atomic renames, the removal of
what a killed run left behind, and ``.npz`` archives that are the same bytes every time.

Every writer of animsynth (outputs and cache entries alike) writes into a hidden
temporary file or staging folder beside its destination and renames it into
place when done. A run killed with ``kill -9`` cannot clean up after itself, so
the names carry who made them, ``<host>-<pid>-<random>``, and the next writer
into the same folder removes the ones whose process is gone: a process of this
host that no longer exists, or, for another host sharing the folder, a file
older than :data:`FOREIGN_AGE_S`. Only names of these two shapes are ever
touched:

- ``.<name>.<tag>.tmp``, a file being written (:func:`temporary_name`);
- ``.animsynth-staging-<tag>``, a folder of files written as a group.

A re-run must write byte-identical files, so :func:`write_npz` stamps every
archive member with one fixed date instead of the clock's.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import socket
import time
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

import numpy as np

STAGING_PREFIX = ".animsynth-staging-"
FOREIGN_AGE_S = 24 * 3600.0
_HOST = re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"
_TAG = r"(?P<host>[A-Za-z0-9]+)-(?P<pid>\d+)-[0-9a-f]+"
_LEFTOVERS = (re.compile(rf"\..+\.{_TAG}\.tmp"), re.compile(rf"{re.escape(STAGING_PREFIX)}{_TAG}"))


def tag() -> str:
    """``<host>-<pid>-<random>``: who is writing, and a part no two writers share."""
    return f"{_HOST}-{os.getpid()}-{secrets.token_hex(4)}"


def temporary_name(name: str) -> str:
    """The hidden name a file called ``name`` is written under before its rename."""
    return f".{name}.{tag()}.tmp"


def staging_name() -> str:
    """The name of a hidden folder for files written as a group."""
    return f"{STAGING_PREFIX}{tag()}"


@contextmanager
def atomic_write(path: str | Path, durable: bool = True) -> Iterator[BinaryIO]:
    """Open a binary file that appears at ``path`` only if the ``with`` block succeeds.

    The data goes to a hidden temporary file in the same folder (a rename is
    atomic only within one file system), is flushed to disk, and is renamed
    over ``path``; on any exception the temporary file is removed and ``path``
    is left as it was. The folder is created if needed, and leftovers of
    killed writers in it are removed first. Permissions follow the umask.

    Parameters
    ----------
    path : the destination file
    durable : flush to the disk before the rename (outputs); a cache entry, which
        is verified when read and costs only a recomputation when lost, skips it

    Yields
    ------
    a binary file object open for writing
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(path.parent)
    temporary = path.with_name(temporary_name(path.name))
    # os.open with mode 0o666 lets the umask decide, as a plain open() would
    # (mkstemp's 0o600 would leave a shared file readable by its owner only).
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(descriptor, "wb") as file:
            yield file
            if durable:
                file.flush()
                os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def remove_leftovers(folder: str | Path) -> list[Path]:
    """Remove the temporary files and staging folders of dead writers in ``folder``.

    Parameters
    ----------
    folder : a folder animsynth writes into; a missing one is left alone

    Returns
    -------
    list of the paths removed
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _LEFTOVERS[0].fullmatch(entry.name) or _LEFTOVERS[1].fullmatch(entry.name)
        if match is None or not _writer_gone(match["host"], int(match["pid"]), entry):
            continue
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            pass  # another process removed it first, or it is not ours to remove
    return removed


def _writer_gone(host: str, pid: int, entry: os.DirEntry) -> bool:
    if host != _HOST:
        try:
            return time.time() - entry.stat(follow_symlinks=False).st_mtime > FOREIGN_AGE_S
        except OSError:
            return False
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError):
        return False  # alive, and someone else's
    return False


# The earliest date a zip archive can hold: members carry it instead of the time of writing.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_npz(file: BinaryIO, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays as an uncompressed ``.npz`` (what ``numpy.load`` reads), byte-identical
    for identical arrays: unlike ``numpy.savez``, no member records when it was written.

    Parameters
    ----------
    file : a binary file open for writing
    arrays : name -> array (any shape and dtype but object)
    """
    with zipfile.ZipFile(file, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
