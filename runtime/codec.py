"""Values to files and back: a JSON tree plus named arrays in one ``.npz``.

The disk cache stores node outputs without pickle: arrays go into the
archive by name, everything else into a JSON tree that refers to them.
Dataclasses are rebuilt field by field from their module and qualified
name, for classes under the ``animsynth.`` namespace or registered with
:func:`allow_dataclass`, so loading a cache entry never runs arbitrary code.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import zipfile
from typing import Any

import numpy as np

from animsynth.graph.scratch import write_npz

ALLOWED_PREFIXES = ["animsynth."]
_ALLOWED_CLASSES: set[str] = set()


class NotSerializable(TypeError):
    """A value the disk cache cannot store; it stays in memory only."""


def allow_dataclass(cls: type) -> type:
    """Let the codec rebuild instances of a dataclass defined outside animsynth."""
    _ALLOWED_CLASSES.add(f"{cls.__module__}:{cls.__qualname__}")
    return cls


def dumps(value: Any) -> bytes:
    """Serialize a value to the bytes of an ``.npz`` archive.

    Raises
    ------
    NotSerializable
        for a value the codec has no rule for.
    """
    arrays: dict[str, np.ndarray] = {}
    tree = _encode(value, arrays)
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
        return _decode(tree, arrays)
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


def _encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return {"float": repr(value)}  # repr keeps nan/inf and every bit
    if isinstance(value, bytes):
        name = f"a{len(arrays)}"
        arrays[name] = np.frombuffer(value, dtype=np.uint8)
        return {"bytes": name}
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise NotSerializable("arrays of Python objects")
        name = f"a{len(arrays)}"
        arrays[name] = value
        return {"array": name}
    if isinstance(value, np.generic):
        return {"scalar": _encode(np.asarray(value), arrays)}
    if isinstance(value, (list, tuple)):
        return {type(value).__name__: [_encode(v, arrays) for v in value]}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise NotSerializable("dicts with non-string keys")
        return {"dict": {k: _encode(v, arrays) for k, v in value.items()}}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        return {"dataclass": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: _encode(getattr(value, f.name), arrays)
                           for f in dataclasses.fields(value)}}
    sparse = _encode_sparse(value, arrays)
    if sparse is not None:
        return sparse
    raise NotSerializable(f"values of type {type(value).__qualname__}")


def _encode_sparse(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    import scipy.sparse as sp

    if not sp.issparse(value):
        return None
    csr = sp.csr_matrix(value)
    return {"sparse": {"shape": list(csr.shape), "matrix": isinstance(value, sp.spmatrix),
                       "data": _encode(csr.data, arrays), "indices": _encode(csr.indices, arrays),
                       "indptr": _encode(csr.indptr, arrays)}}


def _decode(tree: Any, arrays: dict[str, np.ndarray]) -> Any:
    if not isinstance(tree, dict):
        return tree
    (kind, body), *rest = tree.items()
    if kind == "float":
        return float(body)
    if kind == "array":
        return arrays[body]
    if kind == "bytes":
        return arrays[body].tobytes()
    if kind == "scalar":
        return _decode(body, arrays)[()]
    if kind == "list":
        return [_decode(v, arrays) for v in body]
    if kind == "tuple":
        return tuple(_decode(v, arrays) for v in body)
    if kind == "dict":
        return {k: _decode(v, arrays) for k, v in body.items()}
    if kind == "dataclass":
        return _rebuild(body, {k: _decode(v, arrays) for k, v in tree["fields"].items()})
    if kind == "sparse":
        import scipy.sparse as sp

        parts = (_decode(body["data"], arrays), _decode(body["indices"], arrays),
                 _decode(body["indptr"], arrays))
        make = sp.csr_matrix if body["matrix"] else sp.csr_array
        return make(parts, shape=tuple(body["shape"]))
    raise ValueError(f"unknown value kind {kind!r}")


def _rebuild(name: str, fields: dict[str, Any]) -> Any:
    module_name, _, qualname = name.partition(":")
    if name not in _ALLOWED_CLASSES and not any(
            module_name.startswith(p) for p in ALLOWED_PREFIXES):
        raise ValueError(f"refusing to rebuild {name}: not an animsynth dataclass")
    cls: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    if not dataclasses.is_dataclass(cls):
        raise ValueError(f"{name} is not a dataclass")
    # Bypass __init__/__post_init__: the stored fields are already canonical.
    instance = object.__new__(cls)
    for key, value in fields.items():
        object.__setattr__(instance, key, value)
    return instance
