"""The kinds of value the engine handles, each declared once.

Node outputs are plain Python, NumPy and SciPy values, and three parts of the
engine must know every kind of them:

- hashing (:mod:`animsynth.graph.hashing`): the content hash that keys the
  nodes downstream, so a value of an unknown type is an error, never a
  silent cache miss;
- the disk codec (:mod:`animsynth.runtime.codec`): a JSON tree that refers
  to named arrays, so that loading an entry never runs pickle;
- the memory cache (:mod:`animsynth.runtime.cache`): a value's size in
  bytes, which bounds what stays in memory.

Each kind is one :class:`Kind` with the three answers, registered for its
Python types with :func:`register`; :func:`kind_of` finds it through one
:func:`functools.singledispatch` function (subclasses included), as
Hamilton's fingerprinting does. A subclass of a builtin (a str enum's
member) is its builtin value, which is what it decodes to. A kind the disk cannot store says so
(``encode=None``) beside how it hashes, so a value that hashes cannot be
forgotten by the codec: it is stored or it is plainly memory-only. Values of
no registered type are dataclasses (hashed, stored and sized field by
field), SciPy sparse matrices (recognised without importing SciPy, which the
engine does not load), or opaque objects (a solver): sized by the arrays
they hold, neither hashed nor stored.

An encoded value is JSON: None, bools, ints and strings as themselves, any
other kind as ``{tag: body}`` (the tag is the kind's name), arrays by their
name in the archive's ``arrays``. Decoding rebuilds dataclasses only under
the ``animsynth.`` namespace or registered with :func:`allow_dataclass`, field
by field and without calling ``__init__``.

>>> import numpy as np
>>> kind_of(np.zeros(3)).name, kind_of((1, 2.0)).name
('array', 'tuple')
>>> arrays = {}
>>> encode({"x": np.arange(3), "n": 2.5}, arrays)
{'dict': {'x': {'array': 'a0'}, 'n': {'float': '2.5'}}}
>>> decode(encode((None, "s", 1), {}), {})
(None, 's', 1)
>>> nbytes(np.zeros(1000))  # the array's bytes and an object's overhead
8112
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from animsynth.graph.errors import NotSerializable, UnhashableValueError

Arrays = dict[str, np.ndarray]
"""The arrays of one encoded value, by the names its JSON tree refers to them."""


class Hasher(Protocol):
    """What a kind's hash feeds: any hasher with ``update`` (xxhash's, hashlib's)."""

    def update(self, data: bytes | memoryview, /) -> None: ...


@dataclass(frozen=True)
class Kind:
    """How the engine hashes, stores and sizes one kind of value.

    Parameters
    ----------
    name : the kind's name, the tag of its encoded JSON
    hash : ``hash(value, h)`` feeds the value's content (type, dtype and shape
        included) to hasher ``h``; raises UnhashableValueError when it cannot
    nbytes : ``nbytes(value, depth)``, the value's memory footprint in bytes
        (``depth`` counts the opaque objects above it, which bounds the search)
    encode : ``encode(value, arrays)``, the value as JSON with its arrays put in
        ``arrays``; None for a kind the disk cache cannot store
    decode : ``decode(tree, arrays)``, the value back from ``{name: ...}``
    """

    name: str
    hash: Callable[[Any, Hasher], None]
    nbytes: Callable[[Any, int], int]
    encode: Callable[[Any, Arrays], Any] | None = None
    decode: Callable[[dict[str, Any], Arrays], Any] | None = None


_BY_TAG: dict[str, Kind] = {}


def register(kind: Kind, *types: type) -> Kind:
    """Declare ``kind`` for values of ``types`` (and their subclasses); a kind that
    :func:`kind_of` finds otherwise (dataclasses, sparse matrices) gives no types.

    Returns
    -------
    Kind, the one given (so a declaration reads ``ARRAY = register(Kind(...), np.ndarray)``).

    Raises
    ------
    ValueError
        another storable kind already has this name: decoding would not know which.
    """
    if kind.decode is not None:
        if _BY_TAG.setdefault(kind.name, kind) is not kind:
            raise ValueError(f"a value kind named {kind.name!r} is already registered")
    for cls in types:
        kind_of.register(cls)(lambda value, kind=kind: kind)
    return kind


def hash_only(*types: type) -> Callable[[Callable[[Any, Hasher], None]], Callable]:
    """Decorator declaring ``types`` hashed by the decorated function, sized like any
    object and never stored (a handle to a library object that has a content)."""

    def declare(function: Callable[[Any, Hasher], None]) -> Callable:
        register(Kind(types[0].__qualname__, function, _object_nbytes), *types)
        return function

    return declare


@functools.singledispatch
def kind_of(value: Any) -> Kind:
    """The :class:`Kind` of a value: by its type, else a dataclass, a SciPy sparse matrix,
    or an opaque object."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return DATACLASS
    if _is_sparse(value):
        return SPARSE
    return OPAQUE


def update(value: Any, h: Hasher) -> None:
    """Feed a value's content to hasher ``h``, as its kind says.

    Raises
    ------
    UnhashableValueError
        the value, or a value inside it, is of a kind with no fingerprint.
    """
    kind_of(value).hash(value, h)


# Before the registry, a hash-only type was declared with singledispatch's spelling,
# ``animsynth.graph.hashing.update.register(cls)(function)``, and error messages told
# plugin authors so: that spelling keeps working.
update.register = hash_only  # type: ignore[attr-defined]


def nbytes(value: Any, depth: int = 0) -> int:
    """Rough memory footprint of a value: array bytes plus a small overhead per object."""
    return kind_of(value).nbytes(value, depth)


def encode(value: Any, arrays: Arrays) -> Any:
    """A value as JSON, its arrays added to ``arrays`` under the names the JSON uses.

    Raises
    ------
    NotSerializable
        the value, or a value inside it, is of a kind the disk cache cannot store.
    """
    kind = kind_of(value)
    if kind.encode is None:
        raise NotSerializable(f"values of type {type(value).__qualname__} ({kind.name})")
    return kind.encode(value, arrays)


def storable(value: Any) -> bool:
    """Whether the disk cache can store ``value``: every value inside it encodes. Cheap:
    encoding refers to the arrays, it copies none."""
    try:
        encode(value, {})
    except NotSerializable:
        return False
    return True


def decode(tree: Any, arrays: Arrays) -> Any:
    """The value :func:`encode` turned into ``tree`` (and ``arrays``).

    Raises
    ------
    ValueError
        a tag no kind declares, a dataclass that may not be rebuilt, a missing array.
    KeyError, TypeError
        a tree of the right tags in the wrong shape (damaged bytes).
    """
    if not isinstance(tree, dict):
        return tree
    if not tree:
        raise ValueError("an empty value tree")
    tag = next(iter(tree))
    kind = _BY_TAG.get(tag)
    if kind is None or kind.decode is None:
        raise ValueError(f"unknown value kind {tag!r}")
    return kind.decode(tree, arrays)


def _add_array(array: np.ndarray, arrays: Arrays) -> str:
    name = f"a{len(arrays)}"
    arrays[name] = array
    return name


def _object_nbytes(value: Any, depth: int) -> int:
    # An object may say what it holds (``nbytes``); else what it holds in arrays,
    # three objects deep (memory a C library keeps out of sight cannot be counted).
    declared = getattr(value, "nbytes", None)
    if isinstance(declared, (int, np.integer)):
        return int(declared)
    if depth < 3 and hasattr(value, "__dict__"):
        return 64 + sum(nbytes(v, depth + 1) for v in vars(value).values())
    return sys.getsizeof(value)


# -- None, bool, int, str: JSON as they are; float: by repr, which keeps nan, inf and
# every bit. The hash names the Python type, so 1, 1.0 and True differ. A subclass
# (a member of a str enum such as a layer mode) is the builtin value it decodes to.
_BUILTINS = {bool: bool, int: int.__int__, float: float.__float__, str: str.__str__}


def _builtin(value: Any) -> Any:
    """``value`` as the builtin it is an instance of: ``str.__str__``, not a subclass's
    ``__str__``, so a str enum's member is its value."""
    for base, convert in _BUILTINS.items():
        if isinstance(value, base):
            return value if type(value) is base else convert(value)
    return value  # None


def _hash_plain(value: Any, h: Hasher) -> None:
    value = _builtin(value)
    h.update(f"{type(value).__name__}:{value!r}".encode())


def _plain_nbytes(value: Any, depth: int) -> int:
    return sys.getsizeof(value)


PLAIN = register(Kind("plain", _hash_plain, _plain_nbytes,
                      encode=lambda value, arrays: _builtin(value)),
                 type(None), bool, int, str)
FLOAT = register(Kind("float", _hash_plain, _plain_nbytes,
                      encode=lambda value, arrays: {"float": repr(_builtin(value))},
                      decode=lambda tree, arrays: float(tree["float"])), float)


# -- bytes: an array of uint8 in the archive.
def _hash_bytes(value: bytes, h: Hasher) -> None:
    h.update(b"bytes:%d:" % len(value))
    h.update(value)


BYTES = register(Kind("bytes", _hash_bytes, _plain_nbytes,
                      encode=lambda value, arrays: {
                          "bytes": _add_array(np.frombuffer(value, dtype=np.uint8), arrays)},
                      decode=lambda tree, arrays: _array(tree["bytes"], arrays).tobytes()), bytes)


# -- arrays: dtype and shape hashed with the bytes; arrays of Python objects refused,
# since neither their bytes nor an archive say what they hold.
def _hash_array(value: np.ndarray, h: Hasher) -> None:
    if value.dtype.hasobject:
        raise UnhashableValueError("cannot fingerprint an array of Python objects")
    h.update(f"ndarray:{value.dtype.str}:{value.shape}".encode())
    h.update(np.ascontiguousarray(value).data)


def _encode_array(value: np.ndarray, arrays: Arrays) -> Any:
    if value.dtype.hasobject:
        raise NotSerializable("arrays of Python objects")
    return {"array": _add_array(value, arrays)}


def _array(name: Any, arrays: Arrays) -> np.ndarray:
    if not isinstance(name, str) or name not in arrays:
        raise ValueError(f"the value refers to an array {name!r} the archive does not hold")
    return arrays[name]


ARRAY = register(Kind("array", _hash_array, lambda value, depth: value.nbytes + 112,
                      encode=_encode_array,
                      decode=lambda tree, arrays: _array(tree["array"], arrays)), np.ndarray)
# NumPy scalars hash and store as 0-d arrays, so an np.float64 (a subclass of float)
# comes back an np.float64, with the hash it had.
SCALAR = register(Kind("scalar", lambda value, h: _hash_array(np.asarray(value), h),
                       lambda value, depth: value.nbytes,
                       encode=lambda value, arrays: {"scalar": encode(np.asarray(value), arrays)},
                       decode=lambda tree, arrays: decode(tree["scalar"], arrays)[()]),
                  np.generic)


# -- lists, tuples, dicts: their items, in order (a dict's by the repr of its keys).
def _hash_sequence(value: list | tuple, h: Hasher) -> None:
    h.update(f"{type(value).__name__}:{len(value)}".encode())
    for item in value:
        update(item, h)


def _sequence_nbytes(value: list | tuple, depth: int) -> int:
    return 64 + sum(nbytes(v, depth) for v in value)


LIST = register(Kind("list", _hash_sequence, _sequence_nbytes,
                     encode=lambda value, arrays: {"list": [encode(v, arrays) for v in value]},
                     decode=lambda tree, arrays: [decode(v, arrays) for v in tree["list"]]), list)
TUPLE = register(Kind("tuple", _hash_sequence, _sequence_nbytes,
                      encode=lambda value, arrays: {"tuple": [encode(v, arrays) for v in value]},
                      decode=lambda tree, arrays: tuple(decode(v, arrays) for v in tree["tuple"])),
                 tuple)


def _hash_dict(value: dict, h: Hasher) -> None:
    h.update(f"dict:{len(value)}".encode())
    for key in sorted(value, key=repr):
        update(key, h)
        update(value[key], h)


def _encode_dict(value: dict, arrays: Arrays) -> Any:
    if not all(isinstance(k, str) for k in value):
        raise NotSerializable("dicts with non-string keys")  # JSON objects have string keys
    return {"dict": {k: encode(v, arrays) for k, v in value.items()}}


DICT = register(Kind("dict", _hash_dict, lambda value, depth: 64 + sum(
                         nbytes(v, depth) for v in value.values()),
                     encode=_encode_dict,
                     decode=lambda tree, arrays: {k: decode(v, arrays)
                                                  for k, v in tree["dict"].items()}), dict)


# -- SciPy sparse matrices and arrays: canonical CSR, so equal matrices hash alike
# whatever their format or the order of their entries. Found by :func:`kind_of`'s
# fallback rather than by type, so that importing the engine loads no SciPy: a sparse
# value cannot exist before something else loaded scipy.sparse.
def _is_sparse(value: Any) -> bool:
    sparse = sys.modules.get("scipy.sparse")
    return sparse is not None and sparse.issparse(value)


def _hash_sparse(value: Any, h: Hasher) -> None:
    import scipy.sparse as sp

    csr = sp.csr_array(value)
    csr.sum_duplicates()
    csr.sort_indices()
    h.update(f"sparse:{csr.shape}".encode())
    for part in (csr.data, csr.indices, csr.indptr):
        _hash_array(part, h)


def _sparse_nbytes(value: Any, depth: int) -> int:
    # What the matrix holds in its own format, without converting it to count.
    parts = ("data", "indices", "indptr", "row", "col")
    return sum(getattr(value, p).nbytes for p in parts
               if isinstance(getattr(value, p, None), np.ndarray))


def _encode_sparse(value: Any, arrays: Arrays) -> Any:
    import scipy.sparse as sp

    csr = sp.csr_matrix(value)
    return {"sparse": {"shape": list(csr.shape), "matrix": isinstance(value, sp.spmatrix),
                       "data": encode(csr.data, arrays), "indices": encode(csr.indices, arrays),
                       "indptr": encode(csr.indptr, arrays)}}


def _decode_sparse(tree: dict[str, Any], arrays: Arrays) -> Any:
    import scipy.sparse as sp

    body = tree["sparse"]
    parts = (decode(body["data"], arrays), decode(body["indices"], arrays),
             decode(body["indptr"], arrays))
    make = sp.csr_matrix if body["matrix"] else sp.csr_array
    return make(parts, shape=tuple(body["shape"]))


SPARSE = register(Kind("sparse", _hash_sparse, _sparse_nbytes, _encode_sparse, _decode_sparse))


# -- dataclasses (found by :func:`kind_of`'s fallback, having no common base class):
# the class's name and every field, so two classes with the same fields differ.
ALLOWED_PREFIXES = ["animsynth."]
_ALLOWED_CLASSES: set[str] = set()


def allow_dataclass(cls: type) -> type:
    """Let the codec rebuild instances of a dataclass defined outside animsynth."""
    _ALLOWED_CLASSES.add(f"{cls.__module__}:{cls.__qualname__}")
    return cls


def _hash_dataclass(value: Any, h: Hasher) -> None:
    h.update(f"dataclass:{type(value).__module__}.{type(value).__qualname__}".encode())
    for f in dataclasses.fields(value):
        h.update(f.name.encode())
        update(getattr(value, f.name), h)


def _encode_dataclass(value: Any, arrays: Arrays) -> Any:
    cls = type(value)
    return {"dataclass": f"{cls.__module__}:{cls.__qualname__}",
            "fields": {f.name: encode(getattr(value, f.name), arrays)
                       for f in dataclasses.fields(value)}}


def _decode_dataclass(tree: dict[str, Any], arrays: Arrays) -> Any:
    name = tree["dataclass"]
    fields = {k: decode(v, arrays) for k, v in tree["fields"].items()}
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


DATACLASS = register(Kind("dataclass", _hash_dataclass,
                          lambda value, depth: 64 + sum(nbytes(getattr(value, f.name), depth)
                                                        for f in dataclasses.fields(value)),
                          _encode_dataclass, _decode_dataclass))


# -- anything else: an object the engine can hold in memory and size, nothing more.
def _refuse_hash(value: Any, h: Hasher) -> None:
    raise UnhashableValueError(
        f"cannot fingerprint a value of type {type(value).__module__}.{type(value).__qualname__}; "
        "declare its kind with animsynth.graph.values.register (or hash_only), or declare the "
        "output port memory_only=True"
    )


OPAQUE = Kind("object", _refuse_hash, _object_nbytes)
