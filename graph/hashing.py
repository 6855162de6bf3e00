"""Content fingerprints of values, files and recipes.

``content_hash`` is one :func:`functools.singledispatch` function with a
registration per value type, so a new kind of value gets hashed by adding
one function, and a value of an unknown type is an error
(:class:`~animsynth.graph.errors.UnhashableValueError`) rather than a silent
cache miss. Arrays hash their dtype and shape with their bytes, so arrays
that differ only in either hash differently. Dataclasses hash their class
name and fields.

Digests are 128-bit xxh3, in hex. A node's *recipe key* hashes what determines its outputs: its type id and
version, its parameters in canonical form, the content hashes of its inputs
and of the files it reads.
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import json
import os
import re
from pathlib import Path
from stat import S_ISREG
from typing import Any

import numpy as np
import xxhash

from animsynth.graph.errors import UnhashableValueError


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


@functools.singledispatch
def update(value: Any, h) -> None:
    """Feed a value's content to hasher ``h``; one registration per value type."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"dataclass:{type(value).__module__}.{type(value).__qualname__}".encode())
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            update(getattr(value, f.name), h)
        return
    raise UnhashableValueError(
        f"cannot fingerprint a value of type {type(value).__module__}.{type(value).__qualname__}; "
        "register it with animsynth.graph.hashing.update.register, or declare the output "
        "port memory_only=True"
    )


@update.register
def _(value: np.ndarray, h) -> None:
    if value.dtype.hasobject:
        raise UnhashableValueError("cannot fingerprint an array of Python objects")
    h.update(f"ndarray:{value.dtype.str}:{value.shape}".encode())
    h.update(np.ascontiguousarray(value).data)


@update.register
def _(value: np.generic, h) -> None:
    update(np.asarray(value), h)


@update.register(type(None))
@update.register(bool)
@update.register(int)
@update.register(float)
@update.register(str)
def _(value, h) -> None:
    h.update(f"{type(value).__name__}:{value!r}".encode())


@update.register
def _(value: bytes, h) -> None:
    h.update(b"bytes:%d:" % len(value))
    h.update(value)


@update.register(list)
@update.register(tuple)
def _(value, h) -> None:
    h.update(f"{type(value).__name__}:{len(value)}".encode())
    for item in value:
        update(item, h)


@update.register
def _(value: dict, h) -> None:
    h.update(f"dict:{len(value)}".encode())
    for key in sorted(value, key=repr):
        update(key, h)
        update(value[key], h)


def _register_sparse() -> None:
    import scipy.sparse as sp

    @update.register(sp.sparray)
    @update.register(sp.spmatrix)
    def _(value, h) -> None:
        csr = sp.csr_array(value)
        csr.sum_duplicates()
        csr.sort_indices()
        h.update(f"sparse:{csr.shape}".encode())
        for part in (csr.data, csr.indices, csr.indptr):
            update(part, h)


_register_sparse()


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
