"""Values to files and back: a JSON tree plus named arrays in one ``.npz``.

The disk cache stores node outputs without pickle: arrays go into the
archive by name, everything else into a JSON tree that refers to them. How
each kind of value becomes JSON and arrays, and which kinds cannot be stored,
is its declaration in :mod:`animsynth.graph.values` (the same one hashing
uses); dataclasses are rebuilt only for classes under the ``animsynth.``
namespace or registered with :func:`~animsynth.graph.values.allow_dataclass`,
so loading a cache entry never runs arbitrary code. This module owns the
archive: every member's header is checked against the bytes it holds before
anything is allocated, and any damage reads as one ValueError.

>>> import numpy as np
>>> loads(dumps({"x": np.arange(3), "n": 2.5}))
{'x': array([0, 1, 2]), 'n': 2.5}
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np

from animsynth.graph import values
from animsynth.graph.scratch import write_npz


def dumps(value: Any) -> bytes:
    """Serialize a value to the bytes of an ``.npz`` archive.

    Raises
    ------
    animsynth.graph.errors.NotSerializable
        the value holds a kind that cannot be stored (:func:`animsynth.graph.values.storable`).
    """
    arrays: dict[str, np.ndarray] = {}
    tree = values.encode(value, arrays)
    buffer = io.BytesIO()
    arrays["__tree__"] = np.frombuffer(json.dumps(tree).encode(), dtype=np.uint8)
    write_npz(buffer, arrays)
    return buffer.getvalue()


def loads(data: bytes) -> Any:
    """The value :func:`dumps` serialized.

    Raises
    ------
    ValueError
        the bytes are not an archive this codec wrote (truncated, corrupt).
    """
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            arrays = {info.filename.removesuffix(".npy"): _read_member(archive, info)
                      for info in archive.infolist()}
        tree = json.loads(arrays.pop("__tree__").tobytes().decode())
        return values.decode(tree, arrays)
    except Exception as error:  # noqa: BLE001 - a damaged archive may raise anything zipfile
        # or numpy can (NotImplementedError for a bogus zip version, struct.error, ...):
        # every such failure means the same, bytes this codec did not write.
        raise ValueError(f"not a readable cache value: {error!r}"[:300]) from error


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    """One array of the archive, its header's claim checked against the bytes present
    before anything is allocated (a damaged header must not ask for terabytes)."""
    if info.compress_type != zipfile.ZIP_STORED or info.file_size != info.compress_size:
        raise ValueError(f"{info.filename}: not stored as this codec writes it")
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
        if dtype.hasobject:
            raise ValueError(f"{info.filename}: object arrays are never stored")
        count = int(np.prod(shape, dtype=object))
        if count * dtype.itemsize > info.file_size - member.tell():
            raise ValueError(f"{info.filename}: header claims more bytes than it holds")
        body = member.read(count * dtype.itemsize)
    array = np.frombuffer(body, dtype=dtype, count=count).copy()
    return array.reshape(shape, order="F" if fortran else "C")
