"""Toy node types for the engine's tests: arithmetic on arrays, no geometry.

Loaded by the CLI through ``ANIMSYNTH_PLUGINS=toynodes`` (with this folder
on ``PYTHONPATH``), and imported directly by in-process tests.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections import Counter

import numpy as np

from animsynth.graph import In, InputError, Node, Out, Param, hashing, register, types
from animsynth.graph.types import PortType

CALLS: Counter = Counter()  # computes per node id, in this process

FACTOR = PortType("Factor", "a memory-only value, like a factorization")


@register
class Const(Node):
    """An array from a list of numbers."""

    type_id = "toy_const"
    outputs = {"value": Out(types.Number)}
    params = {"value": Param("list", [0.0], items="float", doc="the numbers")}

    def compute(self, ctx, value):
        CALLS[ctx.node_id] += 1
        return np.array(value, dtype=np.float64)


@register
class Add(Node):
    """a + b."""

    type_id = "toy_add"
    inputs = {"a": In(types.Number), "b": In(types.Number)}
    outputs = {"sum": Out(types.Number)}

    def compute(self, ctx, a, b):
        CALLS[ctx.node_id] += 1
        if a.shape != b.shape:
            raise InputError(f"cannot add arrays of shapes {a.shape} and {b.shape}")
        return a + b


@register
class Scale(Node):
    """x times a factor, optionally rounded (so that small changes can give equal outputs)."""

    type_id = "toy_scale"
    inputs = {"x": In(types.Number)}
    outputs = {"y": Out(types.Number)}
    params = {"factor": Param("float", 1.0, range=(-100, 100), doc="multiplier"),
              "round": Param("bool", False, doc="round the result to integers")}

    def compute(self, ctx, x, factor, round):
        CALLS[ctx.node_id] += 1
        y = x * factor
        return np.round(y) if round else y


@register
class Total(Node):
    """Sum of any number of arrays."""

    type_id = "toy_total"
    inputs = {"xs": In(types.Number, many=True)}
    outputs = {"total": Out(types.Number)}

    def compute(self, ctx, xs):
        CALLS[ctx.node_id] += 1
        if len({x.shape for x in xs}) > 1:
            raise InputError(f"cannot add arrays of shapes {[x.shape for x in xs]}")
        return sum(xs)


@register
class Split(Node):
    """Two outputs: the positive and the negative parts."""

    type_id = "toy_split"
    inputs = {"x": In(types.Number)}
    outputs = {"positive": Out(types.Number), "negative": Out(types.Number)}

    def compute(self, ctx, x):
        CALLS[ctx.node_id] += 1
        return {"positive": np.maximum(x, 0), "negative": np.minimum(x, 0)}


@register
class Fail(Node):
    """Raises: bad input, or a bug."""

    type_id = "toy_fail"
    inputs = {"x": In(types.Number)}
    outputs = {"y": Out(types.Number)}
    params = {"kind": Param("str", "input", choices=("input", "bug"), doc="what to raise")}

    def compute(self, ctx, x, kind):
        CALLS[ctx.node_id] += 1
        if kind == "input":
            raise InputError("the numbers are unacceptable")
        raise RuntimeError("a bug")


class Opaque:
    """A value the engine can neither hash nor store."""

    def __init__(self, array):
        self.array = array


@register
class Factor(Node):
    """A memory-only value, like a factorization."""

    type_id = "toy_factor"
    inputs = {"x": In(types.Number)}
    outputs = {"solver": Out(FACTOR, memory_only=True)}

    def compute(self, ctx, x):
        CALLS[ctx.node_id] += 1
        return Opaque(x * 2)


@register
class Apply(Node):
    """Uses a memory-only value."""

    type_id = "toy_apply"
    inputs = {"solver": In(FACTOR), "x": In(types.Number)}
    outputs = {"y": Out(types.Number)}

    def compute(self, ctx, solver, x):
        CALLS[ctx.node_id] += 1
        return solver.array + x


@register
class Unhashable(Node):
    """Returns a value with no fingerprint on a normal port (a mistake in a node)."""

    type_id = "toy_unhashable"
    outputs = {"y": Out(types.Number)}

    def compute(self, ctx):
        return Opaque(1)


@register
class Load(Node):
    """An array from a text file."""

    type_id = "toy_load"
    outputs = {"value": Out(types.Number)}
    params = {"path": Param("path", doc="a text file of numbers")}

    def compute(self, ctx, path):
        CALLS[ctx.node_id] += 1
        return np.atleast_1d(np.loadtxt(path))


@register
class Save(Node):
    """Writes an array as text, atomically; fails midway when told to."""

    type_id = "toy_save"
    inputs = {"x": In(types.Number)}
    outputs = {"path": Out(types.File)}
    params = {"path": Param("output_path", doc="where to write"),
              "fail_midway": Param("bool", False, doc="raise after writing half"),
              "pause": Param("float", 0.0, range=(0, 60), doc="seconds to wait after half")}

    def compute(self, ctx, x, path, fail_midway, pause):
        CALLS[ctx.node_id] += 1
        folder = os.path.dirname(path)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-")
        try:
            with os.fdopen(fd, "w") as handle:
                handle.write(" ".join(map(repr, x[: len(x) // 2].tolist())))
                handle.flush()
                ctx.progress(1, 2, "half written")
                time.sleep(pause)
                if fail_midway:
                    raise InputError("disk full (simulated)")
                handle.write(" " + " ".join(map(repr, x[len(x) // 2:].tolist())))
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        return path


@register
class Slow(Node):
    """Sleeps in steps, reporting progress (for interruption and concurrency tests)."""

    type_id = "toy_slow"
    inputs = {"x": In(types.Number)}
    outputs = {"y": Out(types.Number)}
    params = {"seconds": Param("float", 0.1, range=(0, 60), doc="how long"),
              "steps": Param("int", 4, range=(1, 1000), doc="progress steps")}

    def compute(self, ctx, x, seconds, steps):
        CALLS[ctx.node_id] += 1
        for step in range(steps):
            time.sleep(seconds / steps)
            ctx.progress(step + 1, steps, "sleeping")
        return x + 1


class Unstorable:
    """A value the engine can hash (it is registered below) but the disk cache cannot
    store, like a handle to an open library object."""

    def __init__(self, data: bytes):
        self.data = data


hashing.update.register(Unstorable)(lambda value, h: h.update(b"unstorable:" + value.data))


@register
class Pack(Node):
    """Numbers as bytes, and as a hashable value the disk cache cannot keep."""

    type_id = "toy_pack"
    inputs = {"x": In(types.Number)}
    outputs = {"packed": Out(types.Number), "handle": Out(types.Number)}

    def compute(self, ctx, x):
        CALLS[ctx.node_id] += 1
        data = np.asarray(x, dtype=np.float64).tobytes()
        return {"packed": data, "handle": Unstorable(data)}


@register
class Unpack(Node):
    """Bytes (or a handle) back to numbers."""

    type_id = "toy_unpack"
    inputs = {"packed": In(types.Number)}
    outputs = {"x": Out(types.Number)}

    def compute(self, ctx, packed):
        CALLS[ctx.node_id] += 1
        data = packed.data if isinstance(packed, Unstorable) else packed
        return np.frombuffer(data, dtype=np.float64).copy()
