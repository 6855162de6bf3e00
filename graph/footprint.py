"""The files a graph reads and the files it writes, so that no run writes over its inputs.

Inputs are sacred: before anything runs, every path a node writes is checked
against every file any node reads, and a clash is a validation problem
naming both. Paths are compared after resolving symbolic links, and a file
reached through two names (a hard link) is recognised by its inode.

- What a ``path`` parameter reads (:class:`Reads`): the files that are there
  now, and the region it would read more from. A plain file reads itself; a
  folder reads everything under it; a glob or a frame pattern
  (``walk/frame_####.obj``) reads whatever matches it, so a new file that
  matches changes the input too.
- What an ``output_path`` parameter writes (:class:`Written`): the paths it
  creates, and a pattern of the paths it may replace or delete. A node type
  says what its outputs write (:meth:`animsynth.graph.node.Node.written`):
  a single file by default; an OBJ sequence writes frames, a reference and a
  staging folder, and deletes stale frames of its pattern.

The same :class:`Written` records tell a sink which files to check later:
:func:`written_files` lists what exists of them after the node ran, so a
save node whose files were deleted or edited runs again.
"""

from __future__ import annotations

import fnmatch
import glob
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from animsynth.graph.hashing import input_glob


@dataclass(frozen=True)
class Written:
    """The files one output path writes.

    Parameters
    ----------
    paths : the paths the writer creates (for a pattern, representative ones:
        its first frames, its reference, its staging folder's files)
    folder : the folder whose entries ``replaces`` is matched against, if any
    replaces : regular expression fullmatched against a resolved path: the
        files the writer may overwrite or delete besides ``paths``
    """

    paths: tuple[str, ...]
    folder: str | None = None
    replaces: str | None = None


@dataclass(frozen=True)
class Reads:
    """The files one input path reads: ``files`` now (resolved), and ``patterns``
    (absolute ``fnmatch`` patterns) of the paths it would also read if they existed."""

    files: frozenset[Path]
    patterns: tuple[str, ...] = ()

    def covers(self, path: Path) -> bool:
        """Whether writing ``path`` (resolved) would change what this input reads."""
        return path in self.files or any(fnmatch.fnmatchcase(str(path), p) for p in self.patterns)


def resolved(path: str | Path) -> Path:
    """``path`` made absolute with symbolic links followed (as far as it exists)."""
    return Path(os.path.abspath(path)).resolve()


def reads_of(path: str | Path) -> Reads:
    """What an input path reads: a file, a folder (all under it), a glob or a frame pattern.

    Parameters
    ----------
    path : absolute path, as a ``path`` parameter resolved against the graph's folder

    Returns
    -------
    Reads
    """
    pattern = input_glob(path)
    if glob.has_magic(pattern):
        folder, name = os.path.split(pattern)
        files = set()
        for match in glob.glob(pattern):
            files |= _files_under(Path(match))
        anchor = folder if glob.has_magic(folder) else glob.escape(str(resolved(folder)))
        return Reads(frozenset(files), (os.path.join(anchor, name),
                                        os.path.join(anchor, name, "*")))
    path = Path(path)
    if path.is_dir():
        return Reads(frozenset(_files_under(path)),
                     (os.path.join(glob.escape(str(resolved(path))), "*"),))
    return Reads(frozenset({resolved(path)}))


def _files_under(path: Path) -> set[Path]:
    if path.is_dir():
        return {resolved(p) for p in path.rglob("*") if not p.is_dir()}
    return {resolved(path)}


def clashes(written: Written, reads: Reads) -> Path | None:
    """A file that ``written`` would create, overwrite or delete and ``reads`` reads, or None."""
    for path in map(resolved, written.paths):
        if reads.covers(path):
            return path
    identities = {_identity(p) for p in map(resolved, written.paths)} - {None}
    replaces = re.compile(written.replaces) if written.replaces else None
    for file in sorted(reads.files):
        if replaces is not None and replaces.fullmatch(str(file)):
            return file
        if identities and _identity(file) in identities:
            return file
    return None


def overlapping(first: Written, second: Written) -> Path | None:
    """A path both outputs would write, or None."""
    for a, b in ((first, second), (second, first)):
        others = {resolved(p) for p in b.paths}
        pattern = re.compile(b.replaces) if b.replaces else None
        for path in map(resolved, a.paths):
            if path in others or (pattern is not None and pattern.fullmatch(str(path))):
                return path
    return None


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        info = os.stat(path)
    except OSError:
        return None
    return info.st_dev, info.st_ino


def written_files(written: Written) -> list[str]:
    """The files of ``written`` that exist now: its paths, and its folder's entries that
    ``replaces`` matches (the frames a sequence wrote), sorted."""
    found = {str(resolved(p)) for p in written.paths if os.path.isfile(p)}
    if written.folder and written.replaces and os.path.isdir(written.folder):
        pattern = re.compile(written.replaces)
        for entry in os.scandir(written.folder):
            path = str(resolved(entry.path))
            if entry.is_file() and pattern.fullmatch(path):
                found.add(path)
    return sorted(found)


def special_file_problem(path: str | Path) -> str | None:
    """Why ``path`` is not a regular file or folder (a FIFO, a device, a socket), or None.

    Reading a FIFO or ``/dev/zero`` never ends, so such inputs are refused up front.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None  # missing files are reported by the caller, with a close match
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode)
            or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    return f"{os.fspath(path)!r} is {kind}; animsynth reads regular files and folders only"
