"""The registry of value kinds (animsynth.graph.values): every kind hashes, stores and
sizes by one declaration, so the hash of a value and of its stored copy agree, and the
cache keys of existing values do not move."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
import scipy.sparse as sp

from animsynth.graph import values
from animsynth.graph.errors import NotSerializable, UnhashableValueError
from animsynth.graph.hashing import content_hash
from animsynth.graph.scratch import write_npz
from animsynth.runtime import codec


@dataclasses.dataclass
class Pair:
    """A dataclass outside animsynth, allowed to be rebuilt below."""

    left: np.ndarray
    right: list


values.allow_dataclass(Pair)

# One or more values of every storable kind, nested ones included.
SAMPLES = {
    "none": None, "bool": True, "int": -7, "big int": 2**70, "str": "héllo",
    "float": 1.5, "nan": float("nan"), "inf": float("-inf"),
    "bytes": b"\x00\x01abc", "array": np.arange(12.0).reshape(3, 4),
    "fortran array": np.asfortranarray(np.arange(6, dtype=np.int16).reshape(2, 3)),
    "empty array": np.zeros((0, 3), np.float32), "bool array": np.array([True, False]),
    "numpy float": np.float64(2.5), "numpy int": np.int32(3), "numpy bool": np.bool_(True),
    "list": [1, 2.0, "x", None], "tuple": (np.ones(2), b"z", ()),
    "dict": {"b": 1, "a": [np.eye(2), {"deep": (1.0,)}]},
    "csr array": sp.csr_array(np.eye(4)), "csr matrix": sp.csr_matrix(np.eye(3) * 2),
    "coo array": sp.coo_array(np.eye(3)),
    "dataclass": Pair(np.ones(3), [1, (2, "3")]),
}


def same(a, b) -> bool:
    """Equal values of the same types (NaN equal to NaN); sparse ones come back CSR."""
    if sp.issparse(a):
        return (sp.issparse(b) and isinstance(b, sp.spmatrix) == isinstance(a, sp.spmatrix)
                and a.shape == b.shape and (a != b).nnz == 0)
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray | np.generic):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float):
        return a == b or (a != a and b != b)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if dataclasses.is_dataclass(a):
        return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return a == b


def test_the_samples_cover_every_storable_kind():
    declared = {k.name for k in vars(values).values()
                if isinstance(k, values.Kind) and k.encode is not None}
    assert {values.kind_of(v).name for v in SAMPLES.values()} == declared


@pytest.mark.parametrize("name", SAMPLES)
def test_every_kind_round_trips_through_the_codec_with_the_same_hash(name):
    value = SAMPLES[name]
    back = codec.loads(codec.dumps(value))
    assert same(back, value)
    assert content_hash(back) == content_hash(value)
    assert values.storable(value)


def test_a_numpy_float_comes_back_a_numpy_float():
    # np.float64 is a subclass of float: stored as a Python float, its hash would change.
    back = codec.loads(codec.dumps({"x": np.float64(0.1)}))["x"]
    assert type(back) is np.float64 and content_hash(back) == content_hash(np.float64(0.1))


def test_a_str_enum_member_hashes_and_stores_as_its_string():
    from animsynth.graph.enums import StrEnum

    class Mode(StrEnum):
        BLEND = "blend"

    value = {"mode": Mode.BLEND, "n": 1}
    back = codec.loads(codec.dumps(value))
    assert type(back["mode"]) is str and back["mode"] == "blend"
    assert content_hash(back) == content_hash(value) == content_hash({"mode": "blend", "n": 1})


def test_hashes_of_existing_values_are_unchanged():
    # Digests from before the registry: these are the keys of users' disk caches.
    assert content_hash(np.arange(12.0).reshape(3, 4)) == "05acd9700f6632bce804ec01c5d1f294"
    assert content_hash(np.zeros(3, np.float32)) == "00c41fdf18aef5468cbd36ee916cd339"
    assert content_hash(True) == "aa4244837f9740a9865a4e6c5aa9a89f"
    assert content_hash(b"\x00\x01abc") == "cef033900e642e8d53871234dd1d4006"
    assert content_hash(sp.csr_array(np.eye(4))) == "4beeb309211b2b78c843140ffe80f655"
    # A sparse matrix hashes like the same matrix in any other format.
    assert content_hash(sp.csr_matrix(np.eye(3))) == content_hash(sp.coo_array(np.eye(3)))


def test_sizes_are_the_bytes_values_hold():
    assert values.nbytes(np.zeros((10, 10))) == 800 + 112
    assert values.nbytes(np.zeros(5, np.float32)[::2]) == 12 + 112  # a view counts its elements
    assert values.nbytes([np.zeros(100), np.zeros(50)]) == 64 + (800 + 112) + (400 + 112)
    assert values.nbytes({"a": np.zeros(100)}) == 64 + 800 + 112
    assert values.nbytes(Pair(np.zeros(100), [])) == 64 + (800 + 112) + 64
    matrix = sp.random_array((100, 100), density=0.1, format="csr", rng=0)
    assert values.nbytes(matrix) == (matrix.data.nbytes + matrix.indices.nbytes
                                     + matrix.indptr.nbytes)
    assert values.nbytes(np.float64(1.0)) == 8


def test_opaque_objects_are_sized_by_what_they_hold_and_neither_hashed_nor_stored():
    class Solver:
        def __init__(self):
            self.factor = np.zeros(1000)

    solver = Solver()
    assert values.nbytes(solver) == 64 + 8000 + 112
    assert not values.storable(solver) and not values.storable({"s": solver})
    with pytest.raises(UnhashableValueError, match="Solver.*memory_only=True"):
        content_hash([solver])
    with pytest.raises(NotSerializable, match="Solver"):
        codec.dumps({"s": solver})


def test_object_arrays_and_non_string_keys_cannot_be_stored():
    objects = np.array([None, 1], dtype=object)
    with pytest.raises(UnhashableValueError):
        content_hash(objects)
    assert not values.storable(objects)
    assert not values.storable({1: "one"})
    assert content_hash({1: "one"}) != content_hash({"1": "one"})  # hashable all the same


def test_a_hash_only_kind_hashes_but_stays_in_memory():
    class Handle:
        def __init__(self, data: bytes):
            self.data = data

    values.hash_only(Handle)(lambda value, h: h.update(b"handle:" + value.data))
    assert content_hash(Handle(b"x")) == content_hash(Handle(b"x")) != content_hash(Handle(b"y"))
    assert not values.storable(Handle(b"x"))


def test_two_storable_kinds_may_not_share_a_name():
    clash = values.Kind("dict", values.DICT.hash, values.DICT.nbytes,
                        values.DICT.encode, values.DICT.decode)
    with pytest.raises(ValueError, match="'dict' is already registered"):
        values.register(clash, type("Mapping", (), {}))


def test_decoding_refuses_classes_outside_animsynth_and_unknown_kinds():
    with pytest.raises(ValueError, match="refusing to rebuild os:PathLike"):
        values.decode({"dataclass": "os:PathLike", "fields": {}}, {})
    with pytest.raises(ValueError, match="unknown value kind 'pickle'"):
        values.decode({"pickle": "..."}, {})
    with pytest.raises(ValueError, match="does not hold"):
        values.decode({"array": "a9"}, {})


def test_a_damaged_tree_in_an_archive_is_a_value_error():
    # Right tags, wrong shape: a sparse matrix without its parts.
    tree = json.dumps({"dict": {"x": {"sparse": {"shape": [1]}}}}).encode()
    buffer = io.BytesIO()
    write_npz(buffer, {"__tree__": np.frombuffer(tree, dtype=np.uint8)})
    with pytest.raises(ValueError, match="not a readable cache value"):
        codec.loads(buffer.getvalue())
