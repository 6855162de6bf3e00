"""Content fingerprints of values, files and recipes.

``content_hash`` feeds a value to the hasher as its kind says: the kinds
of value, with how each hashes, is stored and is sized, are declared once
in :mod:`animsynth.graph.values`, so a value of an unknown type is an error
(:class:`~animsynth.graph.errors.UnhashableValueError`) rather than a silent
cache miss. Arrays hash their dtype and shape with their bytes, so arrays
that differ only in either hash differently. Dataclasses hash their class
name and fields.

Digests are 128-bit xxh3, in hex. A node's *recipe key* hashes what determines its outputs: its type id and
version, its parameters in canonical form, the content hashes of its inputs
and of the files it reads.
"""

from __future__ import annotations

import glob
import json
import os
import re
from pathlib import Path
from stat import S_ISREG
from typing import Any

import xxhash

from animsynth.graph.values import update


def _hasher() -> xxhash.xxh3_128:
    # 128-bit xxh3: not cryptographic, but collisions between honest values are out
    # of reach, and it hashes ~15 GB/s where blake2b does ~1, which matters for
    # the hundreds of megabytes of gradients an animation has.
    return xxhash.xxh3_128()


def content_hash(value: Any) -> str:
    """Hex digest of a value's content (type, dtype and shape included).

    Raises
    ------
    UnhashableValueError
        for a type with no registered fingerprint.

    Examples
    --------
    >>> import numpy as np
    >>> content_hash(np.zeros(3)) == content_hash(np.zeros(3, dtype=np.float32))
    False
    """
    h = _hasher()
    update(value, h)
    return h.hexdigest()


def canonical_json(value: Any) -> str:
    """JSON text that is equal for equal values (sorted keys, no spaces)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


# Remembered per (path, size, mtime): reading a big input again costs nothing.
_FILE_HASHES: dict[tuple[str, int, int], str] = {}


def input_glob(path: str | Path) -> str:
    """The glob of the files an input path may read: a frame pattern's ``#`` runs become
    ``*`` (``frame_####.obj`` reads frame_0001.obj ... and frame_reference.obj)."""
    folder, name = os.path.split(str(path))
    return os.path.join(folder, re.sub("#+", "*", name))


def file_hash(path: str | Path) -> str:
    """Hex digest of a file's bytes; a folder, glob or frame pattern hashes its sorted files.

    Raises
    ------
    FileNotFoundError
        when nothing exists there.
    """
    text = input_glob(path)
    if glob.has_magic(text):
        return _files_hash(sorted(glob.glob(text)), str(path))
    path = Path(path)
    if path.is_dir():
        files = sorted(str(p) for p in path.rglob("*") if p.is_file())
        return _files_hash(files, text)
    stat = path.stat()
    if not S_ISREG(stat.st_mode):
        # A FIFO or a device would be read forever.
        raise OSError(f"{str(path)!r} is not a regular file; animsynth reads files and folders")
    memo = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if memo not in _FILE_HASHES:
        h = _hasher()
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                h.update(block)
        _FILE_HASHES[memo] = h.hexdigest()
    return _FILE_HASHES[memo]


def _files_hash(files: list[str], where: str) -> str:
    if not files:
        raise FileNotFoundError(f"no files at {where!r}")
    h = _hasher()
    for name in files:
        h.update(os.path.basename(name).encode())
        h.update(file_hash(name).encode())
    return h.hexdigest()


def recipe_key(type_id: str, version: int, params: dict[str, Any],
               inputs: dict[str, str | list[str]], files: dict[str, str]) -> str:
    """Hex digest of everything that determines a node's outputs.

    Parameters
    ----------
    type_id, version : the node type
    params : every parameter, defaults included, in canonical form
    inputs : input port -> content hash (a list for ``many`` ports)
    files : path parameter -> file content hash
    """
    h = _hasher()
    h.update(canonical_json({"type": type_id, "version": version, "params": params,
                             "inputs": inputs, "files": files}).encode())
    return h.hexdigest()
